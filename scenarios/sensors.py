"""Truth to 2D detections: what each camera of a rig would report, frame by frame.

Per camera and frame: project the drones with ``Camera.project`` (raw pixels, lens
distortion applied), keep those inside the image and not occluded, merge drones
whose projected centres are closer than ``merge_px`` into one blob, drop blobs with
probability ``1 - p_detect``, add Gaussian centre noise and Poisson clutter. A whole
camera frame may be dropped (no rows for that camera at that frame).

Everything is vectorised over all frames of one camera at a time; merging uses a
uniform grid hash with cell ``merge_px`` (neighbours lie in adjacent cells), so it is
linear in the number of projections rather than quadratic per frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from geometry.camera import Camera
from geometry.errors import InputError
from geometry.rig import Rig
from scenarios.tables import DetectionTable, TruthTable

# Half of the 3 x 3 cell neighbourhood: each unordered pair of cells is visited once.
_HALF_NEIGHBOURS = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))


@dataclass(frozen=True)
class SensorModel:
    """Detector behaviour, identical for every camera.

    Attributes
    ----------
    pixel_sigma_px : std of the Gaussian centre noise per axis (px).
    p_detect : probability that a visible drone (or merged blob) is detected.
    clutter_per_image : Poisson mean of false alarms per delivered camera frame.
    merge_px : drones whose projected centres are closer than this (px) in one image
        give one detection (0 disables merging).
    drone_size_m : drone diameter (m); the box side is ``f * size / depth`` (>= 1 px).
    drop_prob : probability that a camera frame is not delivered at all.
    clutter_size_px : (min, max) side of clutter boxes (px).
    """

    pixel_sigma_px: float = 1.0
    p_detect: float = 0.95
    clutter_per_image: float = 1.0
    merge_px: float = 3.0
    drone_size_m: float = 0.35
    drop_prob: float = 0.0
    clutter_size_px: tuple[float, float] = (3.0, 20.0)

    def __post_init__(self) -> None:
        checks = {
            "pixel_sigma_px": self.pixel_sigma_px >= 0,
            "p_detect": 0 <= self.p_detect <= 1,
            "clutter_per_image": self.clutter_per_image >= 0,
            "merge_px": self.merge_px >= 0,
            "drone_size_m": self.drone_size_m > 0,
            "drop_prob": 0 <= self.drop_prob <= 1,
        }
        allowed = {
            "pixel_sigma_px": ">= 0",
            "p_detect": "in [0, 1]",
            "clutter_per_image": ">= 0",
            "merge_px": ">= 0",
            "drone_size_m": "> 0",
            "drop_prob": "in [0, 1]",
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not np.isfinite(value) or not ok:
                raise InputError(f"{name} must be a number {allowed[name]}, got {value!r}")
        lo, hi = self.clutter_size_px
        if not 0 < lo <= hi:
            raise InputError(f"clutter_size_px must be (min, max) with 0 < min <= max, got {self.clutter_size_px!r}")


@dataclass(frozen=True)
class Occlusion:
    """Drone ``drone_id`` is hidden from camera ``camera`` for ``t0_s <= t <= t1_s``."""

    drone_id: int
    camera: str
    t0_s: float
    t1_s: float


def visibility(
    rig: Rig,
    positions_world: np.ndarray,
    time_s: np.ndarray,
    drone_id: np.ndarray,
    occlusions: Sequence[Occlusion] = (),
) -> np.ndarray:
    """(C, T) bool: camera ``c`` sees truth row ``k`` (in front, inside the image, not occluded).

    Parameters
    ----------
    positions_world : (T, 3) m. time_s, drone_id : (T,).
    """
    names = rig.names
    for occ in occlusions:
        if occ.camera not in names:
            raise InputError(f"occlusion camera must be one of {list(names)}, got {occ.camera!r}")
    seen = np.stack([cam.is_visible(positions_world) for cam in rig.cameras]) if len(rig) else np.zeros((0, 0), bool)
    for occ in occlusions:
        hidden = (drone_id == occ.drone_id) & (time_s >= occ.t0_s) & (time_s <= occ.t1_s)
        seen[rig.index(occ.camera)] &= ~hidden
    return seen


def merge_groups(frame: np.ndarray, centers_px: np.ndarray, merge_px: float) -> np.ndarray:
    """Connected components of "same frame and centres closer than ``merge_px``".

    Parameters
    ----------
    frame : (M,) int frame of each projection.
    centers_px : (M, 2) pixel centres (non-negative, as inside an image).

    Returns
    -------
    labels : (M,) int64, the smallest member index of each point's component.
    """
    m = frame.shape[0]
    labels = np.arange(m, dtype=np.int64)
    if m < 2 or merge_px <= 0:
        return labels
    i, j = _close_pairs(frame.astype(np.int64), centers_px, merge_px)
    while i.size:
        # Label propagation: each point takes the smallest label of its pairs, then jumps.
        new = labels.copy()
        np.minimum.at(new, i, labels[j])
        np.minimum.at(new, j, labels[i])
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def _close_pairs(frame: np.ndarray, px: np.ndarray, merge_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j or cross-cell) in the same frame with centre distance < ``merge_px``."""
    cell = np.floor(px / merge_px).astype(np.int64) + 1  # +1 so neighbour offsets stay >= 0
    nx, ny = int(cell[:, 0].max()) + 2, int(cell[:, 1].max()) + 2
    key = (frame * nx + cell[:, 0]) * ny + cell[:, 1]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    out_i, out_j = [], []
    for dx, dy in _HALF_NEIGHBOURS:
        probe = key + dx * ny + dy
        lo = np.searchsorted(sorted_key, probe, side="left")
        count = np.searchsorted(sorted_key, probe, side="right") - lo
        i = np.repeat(np.arange(key.size), count)
        start = np.repeat(lo - (np.cumsum(count) - count), count)
        j = order[start + np.arange(i.size)]
        keep = (i < j) if (dx, dy) == (0, 0) else np.ones(i.size, bool)
        keep &= np.sum((px[i] - px[j]) ** 2, axis=1) < merge_px**2
        out_i.append(i[keep])
        out_j.append(j[keep])
    return np.concatenate(out_i), np.concatenate(out_j)


@dataclass(frozen=True)
class _Blobs:
    """Detections of one camera before sorting: (B,) columns."""

    frame: np.ndarray
    centers_px: np.ndarray
    sizes_px: np.ndarray
    scores: np.ndarray
    truth_id: np.ndarray
    merged_count: np.ndarray


def _merge(frame, px, size, score, depth, drone, labels) -> _Blobs:
    """One blob per label: score*area-weighted centre, union box, max score, nearest drone's id."""
    order = np.lexsort((depth, labels))  # by label, nearest first within a label
    lab = labels[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    px, size, score, frame, drone = px[order], size[order], score[order], frame[order], drone[order]
    w = score * size[:, 0] * size[:, 1]
    wsum = np.add.reduceat(w, starts)
    centre = np.add.reduceat(px * w[:, None], starts) / wsum[:, None]
    lo = np.minimum.reduceat(px - size / 2, starts)
    hi = np.maximum.reduceat(px + size / 2, starts)
    count = np.diff(np.r_[starts, lab.size])
    return _Blobs(frame[starts], centre, hi - lo, np.maximum.reduceat(score, starts), drone[starts], count)


def _true_blobs(
    cam: Camera, truth: TruthTable, rows: np.ndarray, model: SensorModel, rng: np.random.Generator
) -> _Blobs:
    """Blobs of the visible truth rows ``rows`` in camera ``cam``, before misses and noise."""
    if rows.size == 0:
        z = np.zeros(0, np.int64)
        return _Blobs(z, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), z, z)
    pos = truth.position[rows]
    px = cam.project(pos)
    depth = cam.to_camera(pos)[:, 2]
    side = np.maximum(cam.focal_px * model.drone_size_m / depth, 1.0)
    size = np.column_stack([side, side])
    score = 0.5 + 0.5 * rng.beta(5.0, 2.0, size=rows.size)  # confident, mostly 0.8-0.95
    frame = truth.frame[rows]
    labels = merge_groups(frame, px, model.merge_px)
    return _merge(frame, px, size, score, depth, truth.drone_id[rows], labels)


def _clutter(cam: Camera, frames: np.ndarray, model: SensorModel, rng: np.random.Generator) -> _Blobs:
    """Poisson(clutter_per_image) false alarms per delivered frame, uniform over the image."""
    count = rng.poisson(model.clutter_per_image, size=frames.size)
    n = int(count.sum())
    centre = rng.uniform(0.0, 1.0, size=(n, 2)) * (cam.width, cam.height)
    size = rng.uniform(*model.clutter_size_px, size=(n, 2))
    score = 0.05 + 0.6 * rng.beta(2.0, 4.0, size=n)  # lower than true detections, overlapping
    zeros = np.zeros(n, dtype=np.int64)
    return _Blobs(np.repeat(frames, count), centre, size, score, zeros - 1, zeros)


def _camera_detections(cam, truth, seen, delivered, model, rngs) -> _Blobs:
    """All detections of one camera; ``seen`` (T,) visible rows, ``delivered`` (F,) frame ids."""
    rows = np.flatnonzero(seen & np.isin(truth.frame, delivered))
    blobs = _true_blobs(cam, truth, rows, model, rngs["score"])
    hit = rngs["miss"].random(blobs.frame.size) < model.p_detect
    noisy = blobs.centers_px[hit] + rngs["noise"].normal(0.0, model.pixel_sigma_px, size=(int(hit.sum()), 2))
    noisy = np.clip(noisy, 0.0, (cam.width, cam.height))  # a detector reports inside its image
    true = _Blobs(
        blobs.frame[hit], noisy, blobs.sizes_px[hit], blobs.scores[hit], blobs.truth_id[hit], blobs.merged_count[hit]
    )
    fake = _clutter(cam, delivered, model, rngs["clutter"])
    both = [np.concatenate([getattr(true, f), getattr(fake, f)]) for f in _Blobs.__dataclass_fields__]
    out = _Blobs(*both)
    # Within a frame the order is random, so no consumer can lean on truth order.
    order = np.lexsort((rngs["order"].random(out.frame.size), out.frame))
    return _Blobs(*(getattr(out, f)[order] for f in _Blobs.__dataclass_fields__))


def synthesize_detections(
    rig: Rig,
    truth: TruthTable,
    *,
    model: SensorModel,
    rng: np.random.Generator,
    occlusions: Sequence[Occlusion] = (),
) -> tuple[DetectionTable, np.ndarray]:
    """Noisy detections of every rig camera at every truth frame.

    Parameters
    ----------
    rig : the cameras, in output order.
    truth : every drone at every frame (frames with no drone still need a row to exist
        here; :func:`scenarios.catalog.build_scenario` always writes all drones).
    model : detector behaviour. rng : source of every random draw (split internally
        into independent streams for drops, scores, misses, noise, clutter, order).
    occlusions : drones hidden from one camera over a time interval.

    Returns
    -------
    detections : sorted by frame, then camera in rig order.
    delivered : (F, C) bool, camera ``c`` delivered an image at the ``f``-th frame of
        ``np.unique(truth.frame)``; a dropped camera frame has no rows.
    """
    frames, first = np.unique(truth.frame, return_index=True)
    times = truth.time_s[first]
    seen = visibility(rig, truth.position, truth.time_s, truth.drone_id, occlusions)
    streams = rng.spawn(2 + 5 * len(rig))
    delivered = streams[0].random((frames.size, len(rig))) >= model.drop_prob
    parts = []
    for c, cam in enumerate(rig.cameras):
        rngs = dict(zip(("score", "miss", "noise", "clutter", "order"), streams[2 + 5 * c : 7 + 5 * c]))
        parts.append(_camera_detections(cam, truth, seen[c], frames[delivered[:, c]], model, rngs))
    frame = np.concatenate([p.frame for p in parts])
    cam_idx = np.concatenate([np.full(p.frame.size, c) for c, p in enumerate(parts)])
    order = np.lexsort((cam_idx, frame))  # stable: keeps the per-camera order within (frame, camera)
    cat = {f: np.concatenate([getattr(p, f) for p in parts])[order] for f in _Blobs.__dataclass_fields__}
    names = np.array(rig.names, dtype=np.str_)
    table = DetectionTable(
        frame=cat["frame"],
        time_s=times[np.searchsorted(frames, cat["frame"])],
        camera=names[cam_idx[order]] if names.size else np.zeros(0, np.str_),
        centers_px=cat["centers_px"],
        sizes_px=cat["sizes_px"],
        scores=cat["scores"],
        truth_id=cat["truth_id"],
        merged_count=cat["merged_count"],
    )
    return table, delivered
