"""The tracker's outputs on the golden cases equal the pinned ones (``golden_cases.py``).

A refactoring must leave them unchanged; a deliberate change of behaviour rewrites them
(``python tests/tracker/golden_cases.py``) and says so in its commit.
"""

from __future__ import annotations

import numpy as np
import pytest
from golden_cases import CASES, golden_path, run_case


@pytest.mark.parametrize("name", sorted(CASES))
def test_outputs_match_the_pinned_ones(name: str) -> None:
    want = np.load(golden_path(name))
    got = run_case(name)
    for key in ("frame", "id", "status", "ev_frame", "ev_id", "ev_kind"):
        np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name}: {key}")
    # states and variances were stored as float32: equal to that precision
    np.testing.assert_allclose(got["x"], want["x"], rtol=2e-6, atol=1e-5, err_msg=f"{name}: state")
    np.testing.assert_allclose(got["p_diag"], want["p_diag"], rtol=1e-5, atol=1e-9, err_msg=f"{name}: covariance")
