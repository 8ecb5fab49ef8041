"""The optional libraries of the ``batch`` extra, imported on first use with a one-line error."""

from __future__ import annotations

import importlib
from types import ModuleType

from geometry.errors import InputError

#: the libraries ``pip install 'swarmtrack[batch]'`` brings
BATCH_EXTRA = ("dask", "distributed", "pyarrow", "duckdb", "tqdm", "fsspec")


def require(module: str, *, feature: str = "swarmtrack batch / archive") -> ModuleType:
    """Import ``module`` or raise a one-line ``InputError`` naming the extra that brings it."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        root = module.split(".")[0]
        raise InputError(
            f"{feature} needs the optional package {root!r} ({err}); install it with: pip install 'swarmtrack[batch]'"
        ) from None
