"""Where a batch's inputs and its archive live: a local path or any fsspec URL (``s3://``,
``gs://``, ``abfs://``, ``memory://``, ``file://`` ...), as one :class:`Location`.

fsspec comes with the ``batch`` extra; the object-store drivers (s3fs, gcsfs, adlfs) are the
user's to install and are imported by fsspec on the first URL of their protocol. A URL whose
driver is missing, or whose protocol fsspec does not know, is one ``InputError`` line naming
the URL and the package.

A ``file://`` URL is a local path (``local`` is set): the archive then keeps its POSIX folder
renames. Every other protocol is an object store to the archive (no folder rename).
"""

from __future__ import annotations

import posixpath
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from geometry.errors import InputError
from swarmtrack.archive.extra import require

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
#: protocol -> the package that gives fsspec that protocol
DRIVERS = {"s3": "s3fs", "s3a": "s3fs", "gs": "gcsfs", "gcs": "gcsfs", "abfs": "adlfs", "abfss": "adlfs", "az": "adlfs"}


def is_url(text: str | Path) -> bool:
    """Whether ``text`` is ``protocol://...`` (a ``Path`` never is)."""
    return isinstance(text, str) and bool(_URL.match(text))


@dataclass(frozen=True)
class Location:
    """A file or folder: ``text`` as the user wrote it (for messages), the fsspec file system
    ``fs`` and the path on it, and ``local`` when it is on this machine's file system (``fs``
    is None for a plain local path: those need no fsspec)."""

    text: str
    fs: Any
    path: str
    local: Path | None

    def child(self, *names: str) -> Location:
        """The location of ``names`` under this folder."""
        text = posixpath.join(self.text, *names) if is_url(self.text) else str(Path(self.text, *names))
        local = self.local.joinpath(*names) if self.local is not None else None
        return Location(text, self.fs, posixpath.join(self.path, *names), local)

    @property
    def name(self) -> str:
        return posixpath.basename(self.path.rstrip("/"))

    def is_file(self) -> bool:
        return self.local.is_file() if self.local is not None else bool(self.fs.isfile(self.path))

    def is_dir(self) -> bool:
        return self.local.is_dir() if self.local is not None else bool(self.fs.isdir(self.path))

    def read_bytes(self) -> bytes:
        return self.local.read_bytes() if self.local is not None else bytes(self.fs.cat_file(self.path))


def locate(where: str | Path) -> Location:
    """The :class:`Location` of a local path or a URL; an unusable URL is one ``InputError`` line."""
    if not is_url(where):
        path = Path(where)
        return Location(str(where), None, str(path), path)
    text = str(where)
    protocol = text.split("://", 1)[0].lower()
    fsspec = require("fsspec")
    try:
        fs, path = fsspec.core.url_to_fs(text)
    except ImportError as err:
        package = DRIVERS.get(protocol)
        if package is None:
            raise InputError(f"{text}: {protocol}:// URLs need a package fsspec could not import ({err})") from None
        raise InputError(
            f"{text}: {protocol}:// URLs need the optional package {package!r}: pip install {package}"
        ) from None
    except ValueError as err:
        if "protocol not known" in str(err).lower():
            raise InputError(
                f"{text}: unknown URL protocol {protocol!r} (fsspec knows file, memory, s3, gs, abfs, ...)"
            ) from None
        raise InputError(f"{text}: not a usable URL ({err})") from None
    except Exception as err:  # a driver that fails to start (credentials, configuration)
        raise InputError(f"{text}: cannot open ({type(err).__name__}: {err})") from None
    if type(fs).__name__ == "LocalFileSystem":
        return Location(text, fs, path, Path(path))
    return Location(text.rstrip("/"), fs, path.rstrip("/") or path, None)
