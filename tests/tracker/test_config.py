"""Tests for tracker.config.TrackerConfig: validation names the field; chi-square gates."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from geometry.errors import InputError
from tracker.config import TrackerConfig

NAN, INF = float("nan"), float("inf")

BAD_VALUES = [
    ("adaptive_max_scale", 0.5),
    ("adaptive_nis_factor", 0.0),
    ("accel_tau_s", -0.1),
    ("accel_tau_s", np.inf),
    ("accel_level_gain", -1.0),
    ("accel_level_gain", NAN),
    ("turn_tau_s", -1.0),
    ("turn_tau_s", np.inf),
    ("max_turn_rate_radps", 0.0),
    ("max_turn_rate_radps", NAN),
    ("min_drone_size_m", -0.1),
    ("max_drone_size_m", 0.0),
    ("max_speed_mps", 0.0),
    ("max_speed_mps", NAN),
    ("motion", "fast"),
    ("motion", None),
    ("imm", "cv"),
    ("pixel_sigma_px", 0.0),
    ("pixel_sigma_px", -1.0),
    ("pixel_sigma_px", NAN),
    ("pixel_sigma_px", INF),
    ("pixel_sigma_px", "1.0"),
    ("pixel_noise", "estimated"),
    ("pixel_noise", None),
    ("one_view_accel_mps2", -1.0),
    ("one_view_accel_mps2", NAN),
    ("accel_std_mps2", 0.0),
    ("accel_std_mps2", NAN),
    ("accel_std_mps2", INF),
    ("gate_prob", 0.0),
    ("gate_prob", 1.0),
    ("gate_prob", 1.5),
    ("gate_prob", -0.1),
    ("gate_prob", NAN),
    ("init_speed_std_mps", 0.0),
    ("init_speed_std_mps", INF),
    ("confirm_hits", 0),
    ("confirm_hits", 6),
    ("confirm_hits", 2.5),
    ("confirm_hits", True),
    ("confirm_window", 2),
    ("confirm_window", 33),
    ("confirm_window", 5.0),
    ("max_coast_secs", 0.0),
    ("max_coast_secs", -1.0),
    ("max_coast_secs", NAN),
    ("tentative_max_coast_secs", -0.1),
    ("tentative_max_coast_secs", NAN),
    ("reacquire_secs", -1.0),
    ("reacquire_secs", NAN),
    ("reacquire_decouple_s", -1.0),
    ("reacquire_decouple_s", math.inf),
    ("reacquire_max_dist_m", 0.0),
    ("reacquire_max_dist_m", NAN),
    ("min_range_m", -0.5),
    ("min_range_m", NAN),
    ("min_range_m", 2000.0),
    ("max_range_m", 0.0),
    ("max_range_m", NAN),
    ("max_range_m", 0.2),
    ("iekf_iterations", 0),
    ("iekf_iterations", -2),
    ("iekf_iterations", 1.5),
    ("epipolar_gate_sigmas", 0.0),
    ("epipolar_gate_sigmas", NAN),
    ("epipolar_gate_sigmas", INF),
    ("size_ratio_sigma", -0.1),
    ("size_ratio_sigma", NAN),
    ("manoeuvre_accel_mps2", 0.0),
    ("manoeuvre_accel_mps2", INF),
    ("multiview_window_s", -0.1),
    ("multiview_window_s", NAN),
    ("consider_after_s", -1.0),
    ("consider_after_s", INF),
    ("pixel_noise_memory_s", 0.0),
    ("pixel_noise_refresh_s", -0.25),
    ("pixel_noise_refresh_s", NAN),
    ("restore_max_one_view_s", 0.0),
    ("restore_repeat_s", 0.0),
    ("restore_repeat_s", INF),
    ("ghost_heir_max_dist_m", -3.0),
    ("two_point_window_s", -0.25),
    ("two_point_window_s", NAN),
    ("unseen_turn_rate_radps", -0.3),
    ("one_view_turn_tau_s", 0.0),
    ("one_view_turn_tau_s", "4"),
    ("one_view_hold_s", 0.0),
    ("one_view_hold_s", math.inf),
    ("swap_probe_age_s", -0.1),
    ("swap_probe_age_s", NAN),
]


@pytest.mark.parametrize("field, value", BAD_VALUES, ids=[f"{f}={v!r}" for f, v in BAD_VALUES])
def test_bad_value_raises_input_error_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(InputError) as info:
        TrackerConfig(**{field: value})
    assert field in str(info.value)
    assert str(info.value).startswith("tracker config ")


def test_every_field_is_covered_by_a_bad_value() -> None:
    tested = {f for f, _ in BAD_VALUES}
    assert {f.name for f in dataclasses.fields(TrackerConfig)} <= tested


def test_defaults_and_reasonable_settings_are_valid() -> None:
    TrackerConfig()
    TrackerConfig(
        pixel_sigma_px=0.3,
        confirm_hits=1,
        confirm_window=1,
        iekf_iterations=1,
        tentative_max_coast_secs=0.0,
        reacquire_secs=0.0,
        min_range_m=0.0,
        size_ratio_sigma=0.0,
    )
    # limits may be unbounded
    TrackerConfig(max_range_m=INF, max_coast_secs=INF, reacquire_secs=INF, reacquire_max_dist_m=INF)
    TrackerConfig(confirm_hits=np.int64(2), pixel_sigma_px=np.float64(1.5), max_range_m=300)


def test_config_is_frozen() -> None:
    cfg = TrackerConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.pixel_sigma_px = 2.0  # type: ignore[misc]


@pytest.mark.parametrize("gate_prob", [0.9, 0.99, 0.9999])
def test_gate_chi2_is_the_chi_square_quantile(gate_prob: float) -> None:
    cfg = TrackerConfig(gate_prob=gate_prob)
    # closed forms: 2 dof is exponential, -2 ln(1 - p); 1 dof is the squared normal quantile
    assert cfg.gate_chi2(2) == pytest.approx(-2.0 * math.log1p(-gate_prob), rel=1e-10)
    z = math.sqrt(2.0) * _erfinv(gate_prob)
    assert cfg.gate_chi2(1) == pytest.approx(z * z, rel=1e-8)
    assert cfg.gate_chi2(2) < cfg.gate_chi2(4) < cfg.gate_chi2(6)


def _erfinv(y: float) -> float:
    """Inverse error function by bisection on math.erf (independent of scipy)."""
    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.erf(mid) < y else (lo, mid)
    return 0.5 * (lo + hi)


def test_pixel_sigma_is_a_prior_for_the_estimate_and_the_value_when_fixed() -> None:
    assert TrackerConfig().pixel_noise == "auto"
    assert TrackerConfig().initial_pixel_sigma_px > TrackerConfig(pixel_noise="fixed").initial_pixel_sigma_px
    assert TrackerConfig(pixel_sigma_px=0.4).initial_pixel_sigma_px == 0.4
    assert TrackerConfig(pixel_sigma_px=0.4, pixel_noise="fixed").initial_pixel_sigma_px == 0.4
