"""``swarmtrack track --smooth``: collect the causal filter's output, smooth it, write it.

The tracker stays causal; this edge module only observes. :class:`SmoothingCollector` is a
``FrameSink`` that keeps, for every reported track row (confirmed or coasting), the frame,
time, filtered state and full state covariance. At the end :func:`smoothed_tracks` runs
the Rauch–Tung–Striebel smoother (:mod:`tracker.smoother`) over every *continuous* span of
each track and returns tracks.csv columns with smoothed states and covariances;
:func:`write_smoothed_tracks` writes them atomically.

Continuity. A track's rows form one span while the track is reported in consecutive
results and the tracker does not flag a restart. A gap (a retired track whose ID a new track
re-acquired later) or ``FrameResult.restarted`` (a split-view restart, a restored second view,
a re-acquisition hand-over: the state was started afresh under the same ID) starts a new span,
so the smoother never links two filters.

Memory: one row costs 2 × (6 + 21) floats (the filtered and the predicted state and the upper
triangles of their covariances) plus frame, time, id, status, level and input — about 500
bytes, 225 MB for a 5-minute, 50-drone, 30 fps flight.

The model. ``swarmtrack track --smooth`` runs the default tracker unchanged (the causal
``TracksWriter`` file on ``--out`` is replaced atomically at the end; an interrupted run keeps
the causal frames), and the smoother is that filter's own RTS: each result carries every
track's prior of the frame (``FrameResult.predicted_states``, ``predicted_covariances``: the
prediction its update started from, with every noise the predictor added — the adaptive
level, the acceleration input and its error, and for a track one camera alone updates the
line-of-sight noise of an unseen manoeuvre, ``tracker.prediction``), and the smoother takes
``x_{k+1|k}``, ``P_{k+1|k}`` from there (:func:`tracker.smoother.rts_smooth_segments`). A
step whose reported prior cannot have come from the row before by the constant-velocity
transition (``tracker.smoother.follows_prediction``: an input-shaped mean offset, an added
noise positive semi-definite within a tolerance) is a restart nobody flagged: the span is cut
there and one warning says so.

For results that carry no prior (hand-made, or from an older tracker) the smoother rebuilds
the step from what the results show: the level the tracker predicted with
(``accel_level_mps2``, else the configured one) and the acceleration input (``accel_input_mps2``,
else an estimate from the whole record: the mean of the filtered velocity's differences over a
centred window of ±``INPUT_HALF_WINDOW_ROWS`` rows, its sampling variance added to the step's
process noise). That misses the line-of-sight noise of one-camera stretches, where it is
not the filter's model.

Figures (``benchmarks/bench_smoothing.py``, default tracker, swarm-50 σ 0.5 px): smoothed /
causal position RMSE 0.543, 0.512, 0.537 on seeds 1-3 (0.530 of the mean), against 0.567,
0.532, 0.548 (0.549) from the level and input alone (``--without-prior``); the rebuilt model
lost most at births (in a track's first second its RMSE was above the causal one) and in
one-camera stretches. 0.5 is below what any RTS smoother of a consistent constant-velocity
filter reaches in steady state: its position RMSE ratio is above 0.5 at every
process-to-measurement noise ratio (0.51-0.55 at swarm-50's levels and ranges, from the
Riccati equations; tests/tracker/test_smoother_floor.py). ``maneuver`` seeds 1-3: MOTA
0.982/0.949/0.952 -> 0.996/0.994/0.974, no ID switch, RMSE ratio 0.59-0.65.

Safety. No smoothed row leaves its filtered row by more than ``MAX_DEPARTURE_SIGMA`` (3)
filtered position sigmas (:func:`tracker.smoother.limit_departure`), and the rows that would
have are counted in one warning. Under a consistent filter the difference has covariance
``P_k - P_{k|T}``, about half of ``P_k`` in steady state, so ``d² ≈ χ²₃ / 2`` and ~0.1 % of
rows are beyond 3; more means the data disagreed with the filter's covariance there (a
manoeuvre the adaptive level followed late: 1-1.5 % of swarm-50's rows, 17-20 % of
``maneuver``'s) or a restart nobody flagged, and the hold keeps the smoothed track with the
filter's.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from swarmtrack.io import PathLike, TracksWriter, atomic_output, check_writable
from tracker.smoother import follows_prediction, limit_departure, rts_smooth_segments
from tracker.types import STATE_DIM, FrameDetections, FrameResult, TrackStatus

_TRIU = np.triu_indices(STATE_DIM)
#: half-width, rows, of the centred window the acceleration input is estimated over (±0.27 s at 30 fps)
INPUT_HALF_WINDOW_ROWS = 8
#: default bound of a smoothed row's distance from its filtered row, in filtered position sigmas
MAX_DEPARTURE_SIGMA = 3.0
#: rows that would have gone further than this from their filtered row are reported (one warning)
WARN_DEPARTURE_SIGMA = 3.0


class SmoothingCollector:
    """A ``FrameSink`` that records the reported tracks of each result, for smoothing.

    >>> # collector = SmoothingCollector(); track_frames(..., sinks=[collector])
    >>> # columns = smoothed_tracks(collector, accel_std_mps2=config.accel_std_mps2)
    """

    def __init__(self) -> None:
        self._blocks: list[tuple[np.ndarray, ...]] = []
        self._results = 0
        self._last_frame: int | None = None
        self.rows = 0

    def log_frame(self, detections: FrameDetections, result: FrameResult) -> None:
        """FrameSink interface: record ``result`` (the detections are not needed)."""
        self.add(result)

    def add(self, result: FrameResult) -> None:
        """Record the confirmed and coasting tracks of one result (results in frame order)."""
        if self._last_frame is not None and result.frame <= self._last_frame:
            raise ValueError(f"frames must increase: frame {result.frame} after {self._last_frame}")
        self._last_frame = result.frame
        keep = np.flatnonzero(result.reported())
        n = keep.size
        P = np.asarray(result.covariances)[keep]
        self._blocks.append(
            (
                np.full(n, result.frame, np.int64),
                np.full(n, float(result.time_s)),
                np.full(n, self._results, np.int64),
                np.asarray(result.track_ids, np.int64)[keep],
                np.array(result.states[keep], np.float64),
                P[:, _TRIU[0], _TRIU[1]],
                np.asarray(result.status, np.int8)[keep],
                np.full(n, np.nan)
                if result.accel_level_mps2 is None
                else np.array(result.accel_level_mps2[keep], np.float64),
                _restarted(result, keep),
                _reported_input(result, keep),
                *_reported_prediction(result, keep),
            )
        )
        self._results += 1
        self.rows += n

    def close(self) -> None:
        """FrameSink interface; nothing to release."""

    def columns(self) -> dict[str, np.ndarray]:
        """Everything recorded: ``frame, time_s, sequence, track_id (R,), state (R, 6),
        state_covariance (R, 6, 6), status (R,) int8, accel_level_mps2 (R,)`` (NaN where the
        tracker reported no level), ``restarted (R,) bool, accel_input_mps2 (R, 3)`` (NaN where
        the results carry no input), ``predicted_state (R, 6), predicted_covariance (R, 6, 6)``
        (the filter's prior of the row; NaN where the results carry none), rows in recording
        order."""
        names = (
            "frame",
            "time_s",
            "sequence",
            "track_id",
            "state",
            "covariance_triu",
            "status",
            "accel_level_mps2",
            "restarted",
            "accel_input_mps2",
            "predicted_state",
            "predicted_triu",
        )
        if not self._blocks:
            empty = {
                "state": np.zeros((0, STATE_DIM)),
                "covariance_triu": np.zeros((0, _TRIU[0].size)),
                "accel_input_mps2": np.zeros((0, 3)),
                "predicted_state": np.zeros((0, STATE_DIM)),
                "predicted_triu": np.zeros((0, _TRIU[0].size)),
            }
            cols: dict[str, np.ndarray] = {k: empty.get(k, np.zeros(0, _EMPTY_DTYPES.get(k, np.int64))) for k in names}
        else:
            cols = {k: np.concatenate([b[i] for b in self._blocks]) for i, k in enumerate(names)}
        cols["state_covariance"] = _full(cols.pop("covariance_triu"))
        cols["predicted_covariance"] = _full(cols.pop("predicted_triu"))
        return cols


def _full(triu: np.ndarray) -> np.ndarray:
    """(R, 6, 6) symmetric matrices from their (R, 21) upper triangles."""
    P = np.zeros((triu.shape[0], STATE_DIM, STATE_DIM))
    P[:, _TRIU[0], _TRIU[1]] = triu
    P[:, _TRIU[1], _TRIU[0]] = triu
    return P


_EMPTY_DTYPES = {"accel_level_mps2": np.float64, "restarted": np.bool_}


def _restarted(result: FrameResult, keep: np.ndarray) -> np.ndarray:
    """(n,) bool ``result.restarted`` of the kept rows (all False for a result without the flag)."""
    flag = np.asarray(result.restarted, bool)
    if flag.shape != (np.asarray(result.track_ids).shape[0],):
        return np.zeros(keep.size, bool)
    return flag[keep].copy()


def _reported_input(result: FrameResult, keep: np.ndarray) -> np.ndarray:
    """(n, 3) the acceleration input of each kept row's next prediction, where the result
    carries one (``accel_input_mps2``, m/s², world); NaN rows otherwise."""
    a = getattr(result, "accel_input_mps2", None)
    if a is None or np.shape(a) != (np.asarray(result.track_ids).shape[0], 3):
        return np.full((keep.size, 3), np.nan)
    return np.array(np.asarray(a, np.float64)[keep])


def _reported_prediction(result: FrameResult, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6), (n, 21): the kept rows' prior of this frame (``predicted_states`` and the upper
    triangle of ``predicted_covariances``) where the result carries them; NaN rows otherwise."""
    M = np.asarray(result.track_ids).shape[0]
    xp, Pp = getattr(result, "predicted_states", None), getattr(result, "predicted_covariances", None)
    if xp is None or Pp is None or np.shape(xp) != (M, STATE_DIM) or np.shape(Pp) != (M, STATE_DIM, STATE_DIM):
        return np.full((keep.size, STATE_DIM), np.nan), np.full((keep.size, _TRIU[0].size), np.nan)
    return np.array(np.asarray(xp, np.float64)[keep]), np.asarray(Pp, np.float64)[keep][:, _TRIU[0], _TRIU[1]]


def _stderr_warning(message: str) -> None:
    print(f"swarmtrack: warning: {message}", file=sys.stderr)


def smoothed_tracks(
    collector: SmoothingCollector,
    *,
    accel_std_mps2: float,
    max_departure_sigma: float = MAX_DEPARTURE_SIGMA,
    warn_departure_sigma: float = WARN_DEPARTURE_SIGMA,
    on_warning: Callable[[str], None] | None = None,
) -> dict[str, np.ndarray]:
    """Smoothed tracks.csv columns of everything ``collector`` recorded.

    Parameters
    ----------
    collector : the sink that observed the run.
    accel_std_mps2 : the tracker's ``TrackerConfig.accel_std_mps2``: the level of the rows
        for which the tracker reported none (the recorded per-row levels take precedence).
    max_departure_sigma : no smoothed row leaves its filtered one by more than this many
        filtered position sigmas (:func:`tracker.smoother.limit_departure`); rows that would
        are held there.
    warn_departure_sigma : rows that would have left by more than this many sigmas are
        counted in one warning (none: no warning).
    on_warning : called with that warning's text (default: one ``swarmtrack: warning:`` line
        on stderr).

    Returns
    -------
    dict with ``frame (M,) int64, time_s (M,) s, track_id (M,) int64, position (M, 3) m,
    velocity (M, 3) m/s, status (M,) str`` (the causal status: ``confirmed`` when a camera
    updated the row, ``coasting`` otherwise), ``covariance (M, 3, 3)`` smoothed position
    covariance (m²) and ``state_covariance (M, 6, 6)``, ``departure_sigma (M,)`` (each row's
    smoothed-to-filtered distance before the hold, in filtered position sigmas); sorted by
    ``(frame, track_id)`` as ``formats.read_tracks`` returns them.
    """
    cols = collector.columns()
    order = np.lexsort((cols["sequence"], cols["track_id"]))
    seq, ids = cols["sequence"][order], cols["track_id"][order]
    new_span = np.ones(order.size, bool)
    new_span[1:] = (ids[1:] != ids[:-1]) | (seq[1:] != seq[:-1] + 1)
    new_span |= cols["restarted"][order]  # a restart or hand-over: a new filter from this row on
    x, t, P_f = cols["state"][order], cols["time_s"][order], cols["state_covariance"][order]
    x_pred, P_pred = cols["predicted_state"][order], cols["predicted_covariance"][order]
    # a step whose reported prior does not follow from the row before (a restart nobody
    # flagged) starts a new span too
    given = np.isfinite(x_pred).all(axis=1) & np.isfinite(P_pred).all(axis=(1, 2))
    step = np.flatnonzero(~new_span[1:] & given[1:])  # rows with a reported step into the next
    unlinked = step[~follows_prediction(x[step], P_f[step], x_pred[step + 1], P_pred[step + 1], t[step + 1] - t[step])]
    new_span[unlinked + 1] = True
    starts = np.flatnonzero(new_span)
    lengths = np.diff(np.append(starts, order.size))
    recorded = cols["accel_level_mps2"][order]
    adaptive = np.isfinite(recorded) & (recorded > 0)  # rows the adaptive tracker (with its input) predicted
    level = np.where(adaptive, recorded, accel_std_mps2)
    accel, accel_var = acceleration_input(x, t, lengths, half_window_rows=INPUT_HALF_WINDOW_ROWS)
    reported = np.all(np.isfinite(cols["accel_input_mps2"][order]), axis=1)  # the filter's own input
    accel[reported] = cols["accel_input_mps2"][order][reported]
    accel_var[reported] = 0.0  # its error is already in the reported level
    accel[~adaptive] = 0.0
    accel_var[~adaptive] = 0.0
    xs, Ps = rts_smooth_segments(
        x,
        P_f,
        t,
        lengths,
        accel_std_mps2=np.sqrt(level * level + accel_var),
        input_mps2=accel,
        predicted=(x_pred, P_pred),
    )
    xs, Ps, departure = limit_departure(x, P_f, xs, Ps, max_sigma=max_departure_sigma)
    far = departure > max(warn_departure_sigma, max_departure_sigma)
    if far.any():
        (on_warning or _stderr_warning)(
            f"--smooth: {int(far.sum())} of {far.size} rows ({np.unique(ids[far]).size} tracks) would have left "
            f"their filtered track by more than {warn_departure_sigma:g} sigma (up to {departure.max():.1f}); "
            f"they were held at {max_departure_sigma:g} sigma (the data disagreed with the filter's covariance there)"
        )
    if unlinked.size:
        (on_warning or _stderr_warning)(
            f"--smooth: {unlinked.size} steps of {np.unique(ids[unlinked]).size} tracks where the tracker's "
            "prediction did not follow from its previous state (a restart it did not flag): smoothed as separate spans"
        )
    out_order = np.lexsort((ids, cols["frame"][order]))
    x, P = xs[out_order], Ps[out_order]
    status = cols["status"][order][out_order]
    return {
        "frame": cols["frame"][order][out_order],
        "time_s": cols["time_s"][order][out_order],
        "track_id": ids[out_order],
        "position": x[:, :3],
        "velocity": x[:, 3:],
        "status": np.where(status == int(TrackStatus.CONFIRMED), "confirmed", "coasting"),
        "covariance": P[:, :3, :3],
        "state_covariance": P,
        "departure_sigma": departure[out_order],
    }


def acceleration_input(
    states: np.ndarray, times_s: np.ndarray, lengths: np.ndarray, *, half_window_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Each row's acceleration over its step to the next, estimated from the filtered record.

    ``states (R, 6)``, ``times_s (R,)`` of segments stored one after the other (``lengths (S,)``,
    rows in time order). A step's raw sample is ``(v_{k+1} - v_k) / dt`` (m/s², world); the
    estimate of row ``k`` is the mean of the samples of its segment within ``half_window_rows``
    rows of it, and its variance per axis (m²/s⁴) the spread of those samples about the mean
    divided by their count. Returns ``(R, 3)`` and ``(R,)``; a segment's last row (no step) and
    one-row segments get 0.
    """
    R = states.shape[0]
    has_next = np.ones(R, bool)
    has_next[(np.cumsum(lengths) - 1)[lengths > 0]] = False
    k = np.flatnonzero(has_next)
    raw = np.zeros((R, 3))
    dt = times_s[k + 1] - times_s[k]
    raw[k] = (states[k + 1, 3:] - states[k, 3:]) / np.maximum(dt, 1e-9)[:, None]
    # windowed sums by cumulative sums, clipped to each segment's rows that have a step
    ends = np.cumsum(lengths)
    seg_start = np.repeat(ends - lengths, lengths)
    seg_last = np.repeat(ends - 1, lengths)  # exclusive end of the rows with a step
    row = np.arange(R)
    lo = np.maximum(row - half_window_rows, seg_start)
    hi = np.maximum(np.minimum(row + half_window_rows + 1, seg_last), lo)
    s1 = np.concatenate([np.zeros((1, 3)), np.cumsum(raw, axis=0)])
    s2 = np.concatenate([np.zeros(1), np.cumsum(np.square(raw).sum(axis=1))])
    n = (hi - lo).astype(np.float64)
    safe = np.maximum(n, 1.0)
    mean = (s1[hi] - s1[lo]) / safe[:, None]
    spread = np.maximum((s2[hi] - s2[lo]) / safe - np.square(mean).sum(axis=1), 0.0) / 3.0
    none = (n == 0) | ~has_next
    mean[none] = 0.0
    return mean, np.where(none, 0.0, spread / safe)


def write_smoothed_tracks(
    path: PathLike, columns: dict[str, np.ndarray], *, with_covariance: bool = True, origin=None
) -> int:
    """Write ``columns`` (from :func:`smoothed_tracks`) as tracks.csv, atomically; returns the rows written.

    The rows go through :class:`swarmtrack.io.TracksWriter` into the temporary file of
    :func:`swarmtrack.io.atomic_output` (same format, byte for byte, as the causal file), which
    then replaces ``path`` in one rename: a reader sees the causal file or the smoothed one,
    never a mixture. ``origin`` (a ``swarmtrack.geodesy.GeodeticOrigin``, as the causal
    writer was given) adds the ``lat_deg, lon_deg, alt_m`` columns of the smoothed positions.
    """
    check_writable(path)
    frame = np.asarray(columns["frame"], np.int64)
    cuts = np.flatnonzero(np.diff(frame)) + 1
    bounds = np.concatenate([[0], cuts, [frame.size]]).astype(np.int64)
    states = np.concatenate([columns["position"], columns["velocity"]], axis=1)
    P = columns.get("state_covariance")
    if P is None:
        P = np.zeros((frame.size, STATE_DIM, STATE_DIM))
        P[:, :3, :3] = columns["covariance"]
    status = np.where(np.asarray(columns["status"]) == "confirmed", TrackStatus.CONFIRMED, TrackStatus.COASTING).astype(
        np.int8
    )
    with atomic_output(path) as tmp, TracksWriter(tmp, with_covariance=with_covariance, origin=origin) as writer:
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            if hi > lo:
                writer.write_frame(
                    _frame_result(
                        int(frame[lo]),
                        float(columns["time_s"][lo]),
                        columns["track_id"][lo:hi],
                        status[lo:hi],
                        states[lo:hi],
                        P[lo:hi],
                    )
                )
        rows = writer.rows_written
    return rows


def _frame_result(frame: int, time_s: float, ids, status, states, P) -> FrameResult:
    """A result carrying only what ``TracksWriter`` reads (the other fields are empty)."""
    n = ids.shape[0]
    zeros = np.zeros(n)
    return FrameResult(
        frame=frame,
        time_s=time_s,
        track_ids=np.asarray(ids, np.int64),
        status=status,
        states=states,
        covariances=P,
        age_s=zeros,
        time_since_update_s=zeros,
        nis=np.full(n, np.nan),
        nis_dof=np.zeros(n, np.int64),
        camera_masks=np.zeros(n, np.int64),
    )
