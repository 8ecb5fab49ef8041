"""The lifecycle (initiator's counterpart, Stone Soup's deleter): confirmation, coasting,
retirement and deletion, and the dormant tracks that stay re-acquirable.

Tentative → confirmed after ``confirm_hits`` stereo hits in the first ``confirm_window``
frames (a stereo hit: two or more cameras within ``multiview_window_s``); confirmed →
coasting when unobserved → retired (dormant) after ``max_coast_secs``; a dormant track
expires after ``reacquire_secs``. A newly confirmed track may take an old ID
(``tracker.reacquisition``). Implausible tracks (too fast, too far) are deleted.
"""

from __future__ import annotations

import math

import numpy as np

from tracker.context import Role, TrackerContext
from tracker.small_arrays import all_true, any_true, filled, popcount, true_indices
from tracker.state import TrackerState
from tracker.track_table import COASTING, CONFIRMED, TENTATIVE, TrackTable
from tracker.types import TrackEvent

_STATUS_OF_UPDATED = np.array([COASTING, CONFIRMED], np.int8)  # a confirmed-like track's status, by update
_POS_VEL_NORMS = np.repeat(np.eye(2), 3, axis=0)  # (6, 2): squared state -> |p|², |v|²


class Lifecycle(Role):
    """``update(...)`` after each frame's update; ``retire_stale`` before its association."""

    def __init__(self, ctx: TrackerContext, state: TrackerState, reacquirer) -> None:
        super().__init__(ctx, state)
        self._reacquirer = reacquirer

    def update(self, frame: int, t: float, masks: np.ndarray, force_delete: np.ndarray) -> list[TrackEvent]:
        cfg = self.config
        tr = self._st.tracks
        events: list[TrackEvent] = []
        updated = masks > 0
        every = all_true(updated)  # the usual frame: no coasting, no one times out
        # A stereo hit: updated now, and by two or more cameras within ``multiview_window_s``
        # (unsynchronised cameras rarely deliver in the same frame; their views of one drone
        # still arrive within a frame interval of each other).
        # Only in frames that show the rig is unsynchronised (images exposed off the frame time,
        # or cameras missing from the frame): a synchronised rig counts per frame.
        got = ((masks[:, None] >> self._view_index) & 1).astype(bool)
        seen = np.where(got, t, tr.view_seen_s)
        tentative = tr.status == TENTATIVE
        if self._st.view_shift is not None or not all_true(self._st.delivered):
            stereo = updated & (np.count_nonzero(seen >= t - self.config.multiview_window_s, axis=1) >= 2)
        else:
            stereo = popcount(masks) >= 2
        window = (1 << cfg.confirm_window) - 1
        hits = ((tr.hits << 1) | stereo) & window
        n_frames = tr.n_frames + 1
        N = len(tr)
        was_confirmed = tr.status == CONFIRMED
        if every:
            last, since = filled(N, t), np.zeros(N)
        else:
            last = np.where(updated, t, tr.last_update_s)
            since = t - last
        if any_true(tentative):
            status = tr.status.copy()
            confirm = tentative & (popcount(hits) >= cfg.confirm_hits) & ~force_delete
            if every:
                drop_tentative = tentative & ~confirm & ~force_delete & (n_frames >= cfg.confirm_window)
                status[~tentative | confirm] = CONFIRMED
                retire = np.zeros(N, bool)
            else:
                drop_tentative = (
                    tentative
                    & ~confirm
                    & ~force_delete
                    & ((n_frames >= cfg.confirm_window) | (since > cfg.tentative_max_coast_secs))
                )
                confirmed_like = ~tentative | confirm
                status[confirmed_like & updated] = CONFIRMED
                status[confirmed_like & ~updated] = COASTING
                retire = confirmed_like & (since > cfg.max_coast_secs) & ~force_delete
            shelve = force_delete & ~tentative  # confirmed tracks a split-view merge removes stay re-acquirable
        else:  # most frames: no tentative track to confirm or drop
            confirm, drop_tentative, shelve = np.zeros(N, bool), np.zeros(N, bool), force_delete
            if every:
                status = tr.status if np.count_nonzero(was_confirmed) == N else filled(N, CONFIRMED, np.int8)
                retire = np.zeros(N, bool)
            else:
                status = _STATUS_OF_UPDATED[updated.view(np.int8)]
                retire = (since > cfg.max_coast_secs) & ~force_delete
        implausible = ~force_delete & self._implausible(tr)
        if any_true(implausible):
            for i in true_indices(implausible):
                events.append(
                    TrackEvent(
                        t,
                        frame,
                        int(tr.ids[i]),
                        "deleted",
                        f"implausible: faster than {cfg.max_speed_mps:g} m/s or beyond {cfg.max_range_m:g} m",
                    )
                )
            force_delete = force_delete | implausible
            retire &= ~implausible
            drop_tentative &= ~implausible
        started_coasting = was_confirmed & ~updated & ~retire
        if not every and any_true(started_coasting):
            for i in true_indices(started_coasting):
                events.append(TrackEvent(t, frame, int(tr.ids[i]), "coasting", "no detection in any camera"))
        if any_true(drop_tentative):
            for i in true_indices(drop_tentative):
                why = (
                    "not confirmed in time" if since[i] <= cfg.tentative_max_coast_secs else "lost before confirmation"
                )
                events.append(TrackEvent(t, frame, int(tr.ids[i]), "deleted", why))
        seen_before = tr.view_seen_s  # each camera's last update before this frame's
        tr = tr.with_(
            status=status,
            hits=hits,
            n_frames=n_frames,
            last_update_s=last,
            view_seen_s=seen,
            last_views=masks if every else np.where(updated, masks, tr.last_views),
        )
        if not every and any_true(retire):
            self._retire(tr.select(retire), t, frame, events)
        if any_true(shelve):
            self.shelve(tr.select(shelve), t)
        alive = ~(drop_tentative | retire | force_delete)
        self._st.alive_rows = alive.nonzero()[0]
        self._st.tracks = tr if all_true(alive) else tr.select(alive)
        new_confirmed = confirm[alive]
        if any_true(new_confirmed):
            before = seen_before if all_true(alive) else seen_before[alive]
            events += self._confirm(new_confirmed.nonzero()[0], t, frame, before)
        self._expire_dormant(t, frame, events)
        return events

    def retire_stale(self, frame: int, t: float, events: list[TrackEvent]) -> None:
        """Retire tracks unobserved for longer than their coast limit *before* association, so
        a long-lost track with a grown covariance cannot claim a new drone's detections."""
        tr = self._st.tracks
        if len(tr) == 0:
            return
        since = t - tr.last_update_s
        if since.max() <= min(self.config.max_coast_secs, self.config.tentative_max_coast_secs):
            return
        tentative = tr.status == TENTATIVE
        stale_confirmed = ~tentative & (since > self.config.max_coast_secs)
        stale_tentative = tentative & (since > self.config.tentative_max_coast_secs)
        if not (any_true(stale_confirmed) or any_true(stale_tentative)):
            return
        for i in true_indices(stale_tentative):
            events.append(TrackEvent(t, frame, int(tr.ids[i]), "deleted", "lost before confirmation"))
        if any_true(stale_confirmed):
            self._retire(tr.select(stale_confirmed), t, frame, events)
        self._st.tracks = tr.select(~(stale_confirmed | stale_tentative))

    def _implausible(self, tr: TrackTable) -> np.ndarray:
        """(N,) tracks moving faster than a drone can, or gone beyond the admissible range."""
        c = self._matcher.centre
        bound = np.abs(tr.x).max(axis=0, initial=0.0)  # the usual frame: every track far inside both limits
        if (
            3.0 * float(bound[3:] @ bound[3:]) <= self.config.max_speed_mps**2
            and math.sqrt(3.0 * float(bound[:3] @ bound[:3])) + math.sqrt(float(c @ c)) <= self.config.max_range_m
        ):
            return np.zeros(len(tr), bool)
        sq = np.square(tr.x) @ _POS_VEL_NORMS  # (N, 2): |p|², |v|²
        range2 = sq[:, 0] - 2.0 * (tr.x[:, :3] @ c) + float(c @ c)  # |p - c|²
        return (sq[:, 1] > self.config.max_speed_mps**2) | (range2 > self.config.max_range_m**2)

    def removal_event(self, row: int, why: str, t: float, frame: int) -> TrackEvent:
        """The event of a track removed as a ghost (split view, pairing swap): a confirmed one
        is ``lost`` and stays re-acquirable (see ``shelve``), a tentative one is ``deleted``."""
        tid = int(self._st.tracks.ids[row])
        if self._st.tracks.status[row] != TENTATIVE and self.config.reacquire_secs > 0:
            return TrackEvent(t, frame, tid, "lost", f"{why}; re-acquirable for {self.config.reacquire_secs:g} s")
        return TrackEvent(t, frame, tid, "deleted", why)

    def shelve(self, removed: TrackTable, t: float) -> None:
        """Keep confirmed tracks re-acquirable (dormant, their states as of ``t``): retired
        ones, and ones removed as ghosts.

        A merged blob or a crossing can make a real drone's track look like a ghost for a
        frame; its drone then gets a new track, which takes the old ID back when it is where
        the old track could have gone (``tracker.reacquisition``) or is its clear heir (``tracker.initiation``).
        A true ghost sits where no drone is, so nothing re-acquires it and it expires with
        the other dormant tracks."""
        if self.config.reacquire_secs > 0 and len(removed):
            self._st.dormant = self._st.dormant.concat(removed)
            self._st.dormant_state_s = np.concatenate([self._st.dormant_state_s, filled(len(removed), t)])

    def _retire(self, retired: TrackTable, t: float, frame: int, events: list[TrackEvent]) -> None:
        for i in range(len(retired)):
            events.append(
                TrackEvent(
                    t,
                    frame,
                    int(retired.ids[i]),
                    "lost",
                    f"unobserved for {self.config.max_coast_secs:g} s; re-acquirable for "
                    f"{self.config.reacquire_secs:g} s",
                )
            )
        if self.config.reacquire_secs > 0:
            self.shelve(retired, t)
        else:
            for i in range(len(retired)):
                events.append(TrackEvent(t, frame, int(retired.ids[i]), "deleted", "unobserved too long"))

    def _expire_dormant(self, t: float, frame: int, events: list[TrackEvent]) -> None:
        if len(self._st.dormant) == 0:
            return
        expired = t - self._st.dormant.last_update_s > self.config.max_coast_secs + self.config.reacquire_secs
        if not any_true(expired):
            return
        for i in true_indices(expired):
            events.append(TrackEvent(t, frame, int(self._st.dormant.ids[i]), "deleted", "not re-acquired"))
        self._st.dormant = self._st.dormant.select(~expired)
        self._st.dormant_state_s = self._st.dormant_state_s[~expired]
        if self._st.heir_of:  # heirs of IDs that are gone no longer inherit anything
            alive = set(self._st.dormant.ids.tolist())
            self._st.heir_of = {k: v for k, v in self._st.heir_of.items() if v in alive}

    def _confirm(self, rows: np.ndarray, t: float, frame: int, seen_before: np.ndarray) -> list[TrackEvent]:
        """Confirm tentative tracks; hand a retired track's ID to one that continues it
        (``seen_before``: (N, V) each camera's last update of each track before this frame)."""
        events = []
        reacquired = self._reacquirer.reclaim_heirs(rows)
        rest = np.array([r for r in rows if int(r) not in reacquired], dtype=np.int64)
        reacquired.update(self._reacquirer.reacquire(rest, t))
        taken_over, coasting_rows = self._reacquirer.take_over_coasting(
            np.array([r for r in rows if int(r) not in reacquired], dtype=np.int64), t
        )
        reacquired.update(taken_over)
        taken_one, one_view_rows = self._reacquirer.take_over_one_view(
            np.array([r for r in rows if int(r) not in reacquired], dtype=np.int64), coasting_rows, seen_before
        )
        reacquired.update(taken_one)
        coasting_rows = np.concatenate([coasting_rows, one_view_rows]).astype(np.int64)
        ids = self._st.tracks.ids.copy()
        for r in rows:
            old = reacquired.get(int(r))
            if old is None:
                events.append(TrackEvent(t, frame, int(ids[r]), "confirmed", "stereo hits"))
            else:
                events.append(
                    TrackEvent(t, frame, old, "reacquired", f"continues as track {old} (was tentative {ids[r]})")
                )
                ids[r] = old
        self._st.tracks = self._st.tracks.with_(ids=ids)
        if coasting_rows.size:  # the coasting tracks whose IDs moved on
            keep = np.ones(len(self._st.tracks), bool)
            keep[coasting_rows] = False
            self._st.tracks = self._st.tracks.select(keep)
            self._st.alive_rows = self._st.alive_rows[keep]
        return events
