"""tracker.chi_square: quantiles bit-identical to scipy.stats.chi2.ppf, and the start-up
it saves (neither scipy.stats nor filterpy's package __init__ on the tracker's import path)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import chi2

from geometry.errors import InputError
from tracker.chi_square import chi2_quantile, chi2_quantiles


@pytest.mark.parametrize("prob", [0.95, 0.99, 0.997, 0.999, 0.9999])
@pytest.mark.parametrize("dof", [1, 2, 3, 4, 5, 6, 7, 9, 13, 2.5, 40])
def test_quantile_equals_scipy_stats(prob: float, dof: float) -> None:
    assert chi2_quantile(prob, dof) == float(chi2.ppf(prob, dof))


def test_quantiles_of_an_array_keep_shape_and_values() -> None:
    dofs = np.array([[1.0, 4.0, 5.0], [4.0, 8.0, 1.0]])
    np.testing.assert_array_equal(chi2_quantiles(0.999, dofs), chi2.ppf(0.999, dofs))


@pytest.mark.parametrize(
    ("prob", "dof", "message"), [(1.0, 2, "probability"), (0.0, 2, "probability"), (0.9, 0, "degrees")]
)
def test_out_of_range_arguments_are_named(prob: float, dof: float, message: str) -> None:
    with pytest.raises(InputError, match=message):
        chi2_quantile(prob, dof)


def test_tracking_imports_neither_scipy_stats_nor_the_filterpy_package() -> None:
    # A tracker step builds Q (filterpy's Q_discrete_white_noise) and every gate (chi-square):
    # neither may pull in scipy.stats or run filterpy/__init__ (which imports all of filterpy).
    code = (
        "import sys, numpy as np\n"
        "from geometry.builders import parallel_stereo_rig\n"
        "from tracker.config import TrackerConfig\n"
        "from tracker.multi_tracker import MultiDroneTracker\n"
        "from tracker.types import CameraDetections, FrameDetections\n"
        "rig = parallel_stereo_rig(baseline_m=1.0, focal_px=960.0, width=1920, height=1080)\n"
        "tr = MultiDroneTracker(rig, TrackerConfig())\n"
        "p = np.array([[0.0, 10.0, 0.0]])\n"
        "for k in range(3):\n"
        "    views = {c.name: CameraDetections(c.project(p), np.full((1, 2), 8.0), np.ones(1)) for c in rig.cameras}\n"
        "    tr.step(FrameDetections(k, k / 30.0, views))\n"
        "bad = sorted(m for m in sys.modules if m == 'filterpy' or m.startswith(('filterpy.', 'scipy.stats')))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
