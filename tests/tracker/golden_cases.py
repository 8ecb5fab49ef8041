"""The golden cases: short scenario runs whose tracker outputs are pinned in ``golden/``.

They cover every path of ``MultiDroneTracker``: many drones on two cameras, unsynchronised
cameras with point detections and one-view stretches, crossings, occlusion, the IMM, a
fixed noise. ``python tests/tracker/golden_cases.py`` rewrites the pinned outputs (only
when a change of the tracker's behaviour is intended).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenarios.catalog import build_scenario
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

GOLDEN_DIR = Path(__file__).with_name("golden")

#: name -> (scenario, seed, scenario overrides, tracker settings)
CASES: dict[str, tuple[str, int, dict, dict]] = {
    "swarm50": ("swarm-50", 1, {"duration_s": 3.0}, {}),
    "random3": ("random", 3, {"duration_s": 6.0}, {}),
    "random11": ("random", 11, {"duration_s": 6.0}, {}),
    "consumer": ("consumer-network", 0, {"duration_s": 25.0}, {}),
    "crossing": ("crossing", 1, {}, {}),
    "occlusion": ("occlusion", 1, {}, {}),
    "maneuver_imm": ("maneuver", 1, {"duration_s": 4.0}, {"motion": "imm"}),
    "airsim_fixed": ("seed-airsim", 2, {"duration_s": 4.0}, {"pixel_noise": "fixed", "pixel_sigma_px": 1.0}),
}


def frames(scenario):
    """The scenario's frames, built here from its detection table (the tracker alone)."""
    rig, det = scenario.rig, scenario.detections
    n_frames, fps = scenario.meta["n_frames"], scenario.meta["params"]["fps"]
    dropped = {c: set(v) for c, v in (scenario.meta["dropped_frames"] or {}).items()}
    t_obs = getattr(det, "t_obs_s", None)
    frame_col, cams = np.asarray(det.frame), np.asarray(det.camera)
    for f in range(n_frames):
        views, t = {}, f / fps
        here = frame_col == f
        for name in rig.names:
            if f in dropped.get(name, ()):
                continue
            rows = np.flatnonzero(here & (cams == name))
            if rows.size:
                t = float(np.asarray(det.time_s)[rows[0]])
            views[name] = CameraDetections(
                det.centers_px[rows],
                det.sizes_px[rows],
                det.scores[rows],
                None if t_obs is None else np.asarray(t_obs, np.float64)[rows],
            )
        yield FrameDetections(frame=f, time_s=t, views=views)


def run_case(name: str) -> dict[str, np.ndarray]:
    """Every frame's outputs of one case, flattened: per track row its frame, ID, status,
    state and covariance diagonal, and per event its frame, ID and kind."""
    scenario_name, seed, overrides, settings = CASES[name]
    s = build_scenario(scenario_name, seed=seed, **overrides)
    tracker = MultiDroneTracker(s.rig, TrackerConfig(**settings))
    out: dict[str, list] = {k: [] for k in ("frame", "id", "status", "x", "p_diag", "ev_frame", "ev_id", "ev_kind")}
    for r in tracker.run(frames(s)):
        n = r.track_ids.size
        out["frame"].append(np.full(n, r.frame))
        out["id"].append(r.track_ids)
        out["status"].append(r.status.astype(np.int64))
        out["x"].append(r.states)
        out["p_diag"].append(np.diagonal(r.covariances, axis1=1, axis2=2))
        for e in r.events:
            out["ev_frame"].append(np.array([e.frame]))
            out["ev_id"].append(np.array([e.track_id]))
            out["ev_kind"].append(np.array([e.kind]))
    empty = {"x": (0, 6), "p_diag": (0, 6)}
    return {k: np.concatenate(v) if v else np.zeros(empty.get(k, (0,))) for k, v in out.items()}


def golden_path(name: str) -> Path:
    return GOLDEN_DIR / f"{name}.npz"


def write_all() -> None:
    GOLDEN_DIR.mkdir(exist_ok=True)
    for name in CASES:
        got = run_case(name)
        np.savez_compressed(
            golden_path(name), **{k: (v.astype(np.float32) if v.dtype == np.float64 else v) for k, v in got.items()}
        )
        print(f"{name}: {got['id'].size} track rows, {got['ev_id'].size} events")


if __name__ == "__main__":
    write_all()
