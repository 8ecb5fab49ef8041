"""Chi-square quantiles for gates and consistency bounds, without importing ``scipy.stats``.

``scipy.stats.chi2.ppf(p, k)`` evaluates ``2 · gammaincinv(k / 2, p)`` (scipy's ``chi2_gen._ppf``)
after its argument checks; reaching it through ``scipy.stats`` costs the whole statistics
package at start-up (about a second and a half on the project's machine). The same
``scipy.special`` function is called here, so every quantile is bit-identical to ``chi2.ppf``
(``tests/tracker/test_chi_square.py`` checks it), and each (probability, dof) pair is computed
once: gates ask for the same few values every frame.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import gammaincinv

from geometry.errors import InputError


@lru_cache(maxsize=256)
def chi2_quantile(prob: float, dof: float) -> float:
    """The ``prob`` quantile of a χ² distribution with ``dof`` degrees of freedom.

    ``prob`` in (0, 1), ``dof`` > 0 (whole or not). Equal to ``scipy.stats.chi2.ppf(prob, dof)``."""
    if not 0.0 < prob < 1.0:
        raise InputError(f"chi-square probability must be in (0, 1), got {prob!r}")
    if not dof > 0.0:
        raise InputError(f"chi-square degrees of freedom must be > 0, got {dof!r}")
    return float(2.0 * gammaincinv(0.5 * float(dof), float(prob)))


def chi2_quantiles(prob: float, dofs: np.ndarray) -> np.ndarray:
    """:func:`chi2_quantile` for each entry of ``dofs`` (any shape), as float64."""
    dofs = np.asarray(dofs, dtype=np.float64)
    values, at = np.unique(dofs, return_inverse=True)
    return np.array([chi2_quantile(prob, v) for v in values.tolist()], dtype=np.float64)[at].reshape(dofs.shape)
