"""Tests for benchmarks/oracle.py: the true-association filter the benchmarks compare against."""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.oracle import OracleConfig, PixelNoise, oracle_tracks, scenario_pixel_noise  # noqa: E402
from geometry.builders import parallel_stereo_rig  # noqa: E402
from geometry.errors import InputError  # noqa: E402
from geometry.triangulation import triangulate  # noqa: E402
from scenarios.metrics import evaluate  # noqa: E402
from scenarios.tables import DetectionTable, TruthTable  # noqa: E402

FPS = 30.0
SIGMA_PX = 1.0


def straight_line_flight(
    seed: int,
    *,
    n_frames: int = 300,
    t_obs_offsets_s: tuple[float, float] | None = None,
    outliers: tuple[float, float] = (0.0, 1.0),
):
    """Two drones on straight lines at 1 m/s, 9-12 m from a 1 m stereo pair (f 960 px), 1 px
    noise, every drone detected in every frame, one clutter point per image. With
    ``t_obs_offsets_s`` each camera exposes at its own offset from the frame time (the
    detections then lie where the drone was at that time) and the table carries ``t_obs_s``.
    ``outliers = (fraction, scale)``: that share of detections has ``scale`` times the noise."""
    rng = np.random.default_rng(seed)
    rig = parallel_stereo_rig(baseline_m=1.0, focal_px=960.0, width=1920, height=1080)
    times = np.arange(n_frames) / FPS
    start = np.array([[-2.0, 9.0, 0.5], [1.5, 12.0, -0.5]])
    vel = np.array([[0.8, 0.5, 0.3], [-0.6, -0.4, 0.6]])
    vel = vel / np.linalg.norm(vel, axis=1, keepdims=True)  # 1 m/s
    truth_rows = []
    det = {k: [] for k in ("frame", "time_s", "camera", "centers_px", "truth_id", "t_obs_s")}
    for f, t in enumerate(times):
        for d in range(2):
            truth_rows.append((f, t, d, start[d] + vel[d] * t, vel[d]))
        for v, cam in enumerate(rig.cameras):
            t_obs = t + (t_obs_offsets_s[v] if t_obs_offsets_s else 0.0)
            pos = start + vel * t_obs
            wide = np.where(rng.random(2) < outliers[0], outliers[1], 1.0)
            px = cam.project(pos) + rng.normal(0.0, SIGMA_PX, (2, 2)) * wide[:, None]
            clutter = rng.uniform((0, 0), (1920, 1080), (1, 2))
            for d, p in enumerate(np.vstack([px, clutter])):
                det["frame"].append(f)
                det["time_s"].append(t)
                det["camera"].append(cam.name)
                det["centers_px"].append(p)
                det["truth_id"].append(d if d < 2 else -1)
                det["t_obs_s"].append(t_obs)
    n = len(det["frame"])
    table = DetectionTable(
        frame=np.array(det["frame"]),
        time_s=np.array(det["time_s"]),
        camera=np.array(det["camera"]),
        centers_px=np.array(det["centers_px"]),
        sizes_px=np.full((n, 2), 10.0),
        scores=np.ones(n),
        truth_id=np.array(det["truth_id"]),
    )
    truth = TruthTable(
        frame=np.array([r[0] for r in truth_rows]),
        time_s=np.array([r[1] for r in truth_rows]),
        drone_id=np.array([r[2] for r in truth_rows]),
        position=np.array([r[3] for r in truth_rows]),
        velocity=np.array([r[4] for r in truth_rows]),
        visible_views=np.full(len(truth_rows), 2),
    )
    return rig, truth, table, times, np.array(det["t_obs_s"])


def raw_triangulation_rmse(rig, truth, table) -> float:
    """RMSE (m) of triangulating each drone's own pair frame by frame."""
    P = np.stack([c.projection for c in rig.cameras])
    errs = []
    for d in (0, 1):
        rows = np.flatnonzero(table.truth_id == d)
        pix = table.centers_px[rows].reshape(-1, 2, 2)  # (frame, camera, 2): left then right each frame
        X = triangulate(P, pix)
        errs.append(X - truth.position[truth.drone_id == d])
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.fixture(scope="module")
def flight():
    return straight_line_flight(3)


def test_rmse_beats_raw_triangulation_and_nees_is_consistent(flight) -> None:
    rig, truth, table, times, _ = flight
    tracks = oracle_tracks(rig, table, frame_times_s=times, pixel_sigma_px=SIGMA_PX)
    ev = evaluate(truth, tracks)
    raw = raw_triangulation_rmse(rig, truth, table)
    assert ev.num_switches == 0 and ev.num_false_positives == 0
    assert ev.mota > 0.99
    assert ev.position_rmse_m < 0.5 * raw
    # A straight line has no acceleration, and the calm process noise is a little more than
    # none: NEES a little under 3 (its mean over ~600 rows has a std of about 0.1 here).
    assert 2.2 < ev.mean_nees_confirmed < 3.5


def test_columns_are_collect_tracks_columns(flight) -> None:
    rig, truth, table, times, _ = flight
    tracks = oracle_tracks(rig, table, frame_times_s=times, pixel_sigma_px=SIGMA_PX)
    assert set(tracks) == {"frame", "time_s", "track_id", "position", "velocity", "status", "covariance"}
    m = tracks["frame"].size
    assert tracks["position"].shape == (m, 3) and tracks["covariance"].shape == (m, 3, 3)
    assert set(tracks["track_id"].tolist()) == {0, 1}  # clutter (truth_id -1) gets no track
    assert np.all(np.diff(tracks["frame"]) >= 0)
    assert np.allclose(tracks["time_s"], times[tracks["frame"]])
    # Started in the first frame (both cameras see both drones at once), every frame after.
    assert m == 2 * times.size
    assert set(tracks["status"].tolist()) == {"confirmed"}


def test_exposure_times_are_used() -> None:
    """Cameras exposing 10 ms and 25 ms after the frame time: fed those times the oracle is as
    good as on a synchronised rig; told the frame times instead it is biased (1 m/s x 17 ms)."""
    rig, truth, table, times, t_obs = straight_line_flight(4, t_obs_offsets_s=(0.010, 0.025))
    columns = {
        k: getattr(table, k) for k in ("frame", "time_s", "camera", "centers_px", "sizes_px", "scores", "truth_id")
    }
    if "t_obs_s" in {f.name for f in fields(DetectionTable)}:
        with_times = DetectionTable(**columns, t_obs_s=t_obs)
    else:  # a table from before the column existed: the oracle reads the attribute alike
        with_times = DetectionTable(**columns)
        object.__setattr__(with_times, "t_obs_s", t_obs)
    good = evaluate(truth, oracle_tracks(rig, with_times, frame_times_s=times, pixel_sigma_px=SIGMA_PX))
    naive = evaluate(truth, oracle_tracks(rig, table, frame_times_s=times, pixel_sigma_px=SIGMA_PX))
    assert good.mean_nees_confirmed < 3.5
    assert good.position_rmse_m < naive.position_rmse_m
    assert naive.mean_nees_confirmed > good.mean_nees_confirmed


def test_heavy_tailed_noise_known_to_the_oracle() -> None:
    """10 % of detections 6x noisier: told the mixture, the oracle gives each outlier the wide
    std and beats the same filter told the core std alone (whose gate drops the worst outliers)
    or the mixture's overall std."""
    rig, truth, table, times, _ = straight_line_flight(6, outliers=(0.1, 6.0))
    mixture = PixelNoise(np.full(2, SIGMA_PX), outlier_fraction=0.1, outlier_scale=6.0)
    overall = SIGMA_PX * np.sqrt(0.9 + 0.1 * 36.0)
    evs = [
        evaluate(truth, oracle_tracks(rig, table, frame_times_s=times, pixel_sigma_px=noise))
        for noise in (mixture, SIGMA_PX, overall)
    ]
    assert evs[0].position_rmse_m < min(evs[1].position_rmse_m, evs[2].position_rmse_m)
    assert 2.0 < evs[0].mean_nees_confirmed < 3.5
    assert evs[2].mean_nees_confirmed < 2.0  # the overall std overstates a core detection's noise


def test_dropped_after_a_long_gap_and_restarted() -> None:
    rig, truth, table, times, _ = straight_line_flight(5, n_frames=150)
    gap = (table.frame >= 40) & (table.frame < 90) & (table.truth_id == 0)  # 1.7 s without drone 0
    tracks = oracle_tracks(rig, table.select(~gap), frame_times_s=times, pixel_sigma_px=SIGMA_PX)
    f0 = tracks["frame"][tracks["track_id"] == 0]
    coast = OracleConfig().max_coast_secs * FPS
    assert f0.max() == 149 and 39 + coast - 1 <= np.setdiff1d(np.arange(40, 90), f0).min() <= 39 + coast + 1
    assert 90 in f0  # restarted the frame it is seen again


def test_pixel_noise_from_meta() -> None:
    rig = parallel_stereo_rig(baseline_m=1.0, focal_px=960.0, width=1920, height=1080)

    class S:
        def __init__(self, meta):
            self.rig, self.meta = rig, meta

    plain = scenario_pixel_noise(S({"params": {"pixel_sigma_px": 0.5}}))
    assert plain.sigma_px.tolist() == [0.5, 0.5] and not plain.heavy_tailed
    by_camera = scenario_pixel_noise(
        S({"params": {"pixel_sigma_px": 0.5}, "pixel_sigma_px_by_camera": {"left": 1.0, "right": 2.0}})
    )
    assert by_camera.sigma_px.tolist() == [1.0, 2.0]
    cams = {
        "right": {"pixel_sigma_px": 3.0, "outlier_fraction": 0.05, "outlier_scale": 4.0},
        "left": {"pixel_sigma_px": 0.7, "outlier_fraction": 0.1, "outlier_scale": 5.0},
    }
    mixture = scenario_pixel_noise(S({"params": {"pixel_sigma_px": 1.5}, "cameras": cams}))  # as random_suite
    assert mixture.sigma_px.tolist() == [0.7, 3.0] and mixture.outlier_scale.tolist() == [5.0, 4.0]
    assert mixture.heavy_tailed
    with pytest.raises(InputError, match="no pixel noise"):
        scenario_pixel_noise(S({"params": {}}))
