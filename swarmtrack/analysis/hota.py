"""HOTA in 3D (Luiten et al., IJCV 2021), computed by the maintained TrackEval package.

TrackEval scores 2D boxes by IoU; here its ``HOTA`` metric is given the 3D rows and a
similarity of distances: ``S = max(0, 1 - d / match_dist_m)`` for a truth and a track row of
one frame ``d`` metres apart. Its localisation thresholds ``α = 0.05 … 0.95`` are then
distances ``d <= (1 - α) match_dist_m``: α = 0.05 is nearly CLEAR-MOT's gate, α = 0.5 half of
it. HOTA, DetA, AssA (and DetRe, DetPr, AssRe, AssPr) are TrackEval's means over α; LocA is
the mean similarity of the matches, ``1 - mean(d) / match_dist_m`` at small α.

The rows are those of :class:`scenarios.metrics.RowOutcomes`: ground-truth rows only ("don't
care" rows out), and the track rows CLEAR-MOT matched to a "don't care" row left out too, so
HOTA counts what MOTA counts.

TrackEval is an optional dependency (``pip install --no-deps 'trackeval>=1.3,<2'``: its declared opencv-python would replace the headless OpenCV); it is imported on
use, and its absence is one :class:`geometry.errors.InputError` line.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from geometry.errors import InputError
from scenarios.metrics import RowOutcomes

#: the HOTA fields reported (TrackEval's names; means over its α thresholds)
FIELDS = ("HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr")


def _trackeval_hota() -> Any:
    try:
        from trackeval.metrics import HOTA  # type: ignore[import-untyped]
    except ImportError as err:
        raise InputError(
            f"HOTA needs the TrackEval package ({err}); install it with: pip install --no-deps 'trackeval>=1.3,<2'"
        ) from None
    return HOTA


class _FrameSimilarity(Sequence):
    """``S`` of one frame on demand: TrackEval reads one frame at a time, so the (n_gt, n_trk)
    matrices of a long, crowded flight are never all held at once."""

    def __init__(self, truth_pos: list[np.ndarray], track_pos: list[np.ndarray], match_dist_m: float) -> None:
        self._t, self._h, self._r = truth_pos, track_pos, match_dist_m

    def __len__(self) -> int:
        return len(self._t)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        d = np.linalg.norm(self._t[k][:, None, :] - self._h[k][None, :, :], axis=2)
        return np.maximum(0.0, 1.0 - d / self._r)

    def __iter__(self) -> Iterator[np.ndarray]:
        return (self[i] for i in range(len(self)))


def trackeval_data(rows: RowOutcomes, *, match_dist_m: float) -> dict[str, Any]:
    """The sequence dict TrackEval's ``eval_sequence`` reads: per frame (all frames of either
    table, in order) the 0-based ids of the counted truth and track rows and their similarity."""
    if not (math.isfinite(match_dist_m) and match_dist_m > 0):
        raise InputError(f"match_dist_m must be finite and > 0, got {match_dist_m}")
    t_keep = np.flatnonzero(rows.truth_real)
    h_keep = np.flatnonzero(~rows.track_ignored)
    _, t_uid = np.unique(rows.truth_id[t_keep], return_inverse=True)
    _, h_uid = np.unique(rows.track_id[h_keep], return_inverse=True)
    t_uid, h_uid = t_uid.reshape(-1), h_uid.reshape(-1)
    frames = np.unique(np.concatenate([rows.truth_frame[t_keep], rows.track_frame[h_keep]]))
    t_of = np.searchsorted(frames, rows.truth_frame[t_keep])
    h_of = np.searchsorted(frames, rows.track_frame[h_keep])
    t_sorted, h_sorted = np.argsort(t_of, kind="stable"), np.argsort(h_of, kind="stable")
    t_split = np.searchsorted(t_of[t_sorted], np.arange(1, frames.size))
    h_split = np.searchsorted(h_of[h_sorted], np.arange(1, frames.size))
    gt_ids = [t_uid[g] for g in np.split(t_sorted, t_split)] if frames.size else []
    tr_ids = [h_uid[g] for g in np.split(h_sorted, h_split)] if frames.size else []
    t_pos = [rows.truth_position_m[t_keep[g]] for g in np.split(t_sorted, t_split)] if frames.size else []
    h_pos = [rows.track_position_m[h_keep[g]] for g in np.split(h_sorted, h_split)] if frames.size else []
    return {
        "num_timesteps": int(frames.size),
        "num_gt_ids": int(t_uid.max() + 1) if t_uid.size else 0,
        "num_tracker_ids": int(h_uid.max() + 1) if h_uid.size else 0,
        "num_gt_dets": int(t_keep.size),
        "num_tracker_dets": int(h_keep.size),
        "gt_ids": gt_ids,
        "tracker_ids": tr_ids,
        "similarity_scores": _FrameSimilarity(t_pos, h_pos, float(match_dist_m)),
    }


def hota_3d(rows: RowOutcomes, *, match_dist_m: float) -> dict[str, float]:
    """HOTA, DetA, AssA, LocA, DetRe, DetPr, AssRe, AssPr (means over α, in [0, 1]) of the
    evaluated rows, by TrackEval's ``HOTA`` metric (module docstring)."""
    HOTA = _trackeval_hota()
    res = HOTA().eval_sequence(trackeval_data(rows, match_dist_m=match_dist_m))
    return {name: float(np.mean(res[name])) for name in FIELDS}
