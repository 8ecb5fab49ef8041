"""The online pixel-noise estimate: converges to each camera's noise, resists outliers."""

import numpy as np
import pytest

from tracker.pixel_noise import HUBER_K2, PixelNoiseEstimator, huber_inflation


def _feed(est: PixelNoiseEstimator, rng, sigmas, *, frames=200, per_frame=20, outlier_frac=0.0, state_ratio=0.7):
    """Innovations y = H e + n with a known state part A = (state_ratio σ_c)² I, per camera (a
    stereo track's prediction is known to a fraction of a pixel)."""
    for k in range(frames):
        views = rng.integers(0, len(sigmas), per_frame)
        state_px = state_ratio * np.asarray(sigmas)[views]
        A = np.eye(2) * (state_px**2)[:, None, None]
        y = (
            rng.normal(0.0, 1.0, (per_frame, 2)) * state_px[:, None]
            + rng.normal(0.0, 1.0, (per_frame, 2)) * np.asarray(sigmas)[views, None]
        )
        bad = rng.random(per_frame) < outlier_frac
        y[bad] += rng.normal(0.0, 15.0, (int(bad.sum()), 2))
        est.observe(k * 0.1, views, y, A)


@pytest.mark.parametrize("sigmas", [(0.3, 0.3), (0.5, 3.0), (4.0, 1.0, 2.0)])
def test_each_camera_converges_to_its_own_noise(sigmas):
    est = PixelNoiseEstimator(len(sigmas), prior_sigma_px=2.0)
    _feed(est, np.random.default_rng(1), sigmas, frames=400)
    np.testing.assert_allclose(est.sigma_px, sigmas, rtol=0.1)


def test_a_few_percent_of_gross_outliers_barely_move_the_estimate():
    robust = PixelNoiseEstimator(2, prior_sigma_px=2.0)
    _feed(robust, np.random.default_rng(2), (1.0, 1.0), outlier_frac=0.03)
    naive_rms = np.sqrt(0.97 * 1.0 + 0.03 * (1.0 + 15.0**2))  # what a plain RMS would say
    assert np.all(robust.sigma_px < 1.35)
    assert naive_rms > 2.5


def test_without_data_the_prior_holds_and_the_state_part_is_not_counted_as_noise():
    est = PixelNoiseEstimator(2, prior_sigma_px=1.5)
    assert np.allclose(est.sigma_px, 1.5 * np.sqrt(1 + 1 / np.sqrt(10)))
    # half the innovations have a state part several times the noise: it must not be taken for noise
    rng = np.random.default_rng(3)
    for k in range(200):
        _feed(est, rng, (0.5, 0.5), state_ratio=0.5 if k % 2 else 3.0, frames=1)
    assert np.all(est.sigma_px < 0.6)


def test_old_data_fades_so_a_noise_change_is_followed():
    est = PixelNoiseEstimator(1, prior_sigma_px=1.0, tau_s=5.0)
    rng = np.random.default_rng(4)
    _feed(est, rng, (1.0,), frames=100)
    for k in range(100, 400):  # the camera gets worse
        y = rng.normal(0.0, 1.0, (20, 2)) + rng.normal(0.0, 3.0, (20, 2))
        est.observe(k * 0.1, np.zeros(20, np.int64), y, np.tile(np.eye(2), (20, 1, 1)))
    assert 2.7 < est.sigma_px[0] < 3.4


def test_huber_inflation_is_one_inside_the_core_and_grows_with_the_distance_outside():
    m2 = np.array([0.0, 1.0, HUBER_K2, 4 * HUBER_K2, np.nan])
    np.testing.assert_allclose(huber_inflation(m2), [1.0, 1.0, 1.0, 2.0, 1.0])
