"""The initiator: tentative tracks from the detections no track took (and those of ghost
suspects), matched across views and triangulated.

A candidate that an existing track observed this frame already explains starts nothing; one
that takes a suspect's detections replaces it (the suspect is removed, and a confirmed one
stays re-acquirable, its clear heir inheriting its ID). A new track's covariance is the
triangulation's, widened for the drone's motion between exposures of unsynchronised views;
its velocity comes from an earlier birth it continues (two-point differencing) or the
velocity prior.
"""

from __future__ import annotations

import itertools
from typing import cast

import numpy as np
from scipy.spatial import cKDTree

from tracker.association import assign
from tracker.context import Role, TrackerContext
from tracker.deferred_initiation import PairHypotheses
from tracker.measurement import MIN_DEPTH_M
from tracker.small_arrays import any_true, filled, true_indices
from tracker.state import TrackerState, point_fits
from tracker.track_table import TENTATIVE, TrackTable
from tracker.types import TrackEvent

_HEIR_RATIO = 0.5  # a removed ghost's heir must be this much nearer than any other new pair it links to
# Deferred initiation engages where same-frame pairing is unreliable: at least this many
# pooled detections with rival partners on their epipolar lines, and this share of those paired
_DENSE_MIN_RIVALLED = 100
_DENSE_RIVALLED_SHARE = 0.3


class Initiator(Role):
    """``spawn(...)``: new tentative tracks from this frame's pooled detections."""

    def __init__(self, ctx: TrackerContext, state: TrackerState, camera_noise, predictor, lifecycle) -> None:
        super().__init__(ctx, state)
        self._camnoise, self._predictor, self._lifecycle = camera_noise, predictor, lifecycle
        self._deferred = PairHypotheses(ctx, state, camera_noise)
        # one-view track ID -> (t s, point m, covariance m²) of ...
        self._lone_seen: dict[int, list] = {}  # ... its last (up to three) candidates
        self._lone_start: dict[int, float] = {}  # ... when its current run of candidates began (s)
        self._no_candidates = self._matcher.match([None] * len(self._cameras))
        for column in vars(self._no_candidates).values():
            column.setflags(write=False)  # shared by every frame without candidates

    def spawn(
        self,
        frame: int,
        t: float,
        leftovers,
        contested,
        views,
        events,
        assignments,
        swap_rows=None,
        size_suspects=None,
        lone_rows=None,
    ):
        """Start tentative tracks from the pooled detections; returns (candidates, n_born, removed)
        where ``removed`` (post-lifecycle rows) are two-view tracks a three-view drone replaced, or
        (``swap_rows``, post-lifecycle) crossed pairs whose two detections both went to new pairs,
        or (``size_suspects``, post-lifecycle rows) pairs whose boxes disagree with their range
        and one of whose detections went to a new pair, or (``lone_rows``, post-lifecycle) one-view
        tracks whose detection a repeating stereo pair they do not fit took."""
        removed = np.zeros(len(self._st.tracks), bool)
        ideal_by_view = {v: ideal for v, _, ideal in views}
        sizes = {v: dets.sizes_px for v, dets, _ in views}
        followed = self._follow_ambiguous(t, leftovers, contested, ideal_by_view, sizes)
        if followed is not None:
            leftovers, contested, ripe = followed
        else:
            ripe = None
        left_px = [None if idx is None else ideal_by_view[v][idx] for v, idx in enumerate(leftovers)]
        if not self._matcher.may_match(left_px):  # the usual frame: clutter off every epipolar line
            return self._no_candidates, self._start_followed(ripe, t, frame, events, assignments), removed
        left_sizes = [
            None if idx is None else np.sqrt(sizes[v][idx, 0] * sizes[v][idx, 1]) for v, idx in enumerate(leftovers)
        ]
        cand = self._matcher.match(left_px, left_sizes)
        K = cand.positions_world.shape[0]
        if K == 0:
            return cand, self._start_followed(ripe, t, frame, events, assignments), removed
        det = cand.det_index
        owners = filled(det.shape, -1, dtype=np.int64)
        for v in range(det.shape[1]):
            hit = det[:, v] >= 0
            if contested[v] is not None and any_true(hit):
                owners[hit, v] = contested[v][det[hit, v]]
        n_views = (det >= 0).sum(axis=1)
        for k in true_indices(cast(np.ndarray, (owners >= 0).any(axis=1))):  # (n,): the stubs allow a scalar
            for r in np.unique(owners[k][owners[k] >= 0]):
                if point_fits(self._st.tracks, self._gate3, int(r), cand.positions_world[k], cand.covariances[k]):
                    owners[k][owners[k] == r] = -2  # the holder's own drone: not a replacement
        steals = (owners != -1).any(axis=1) & ~(owners == -2).any(axis=1)
        owners[owners == -2] = -1
        uses_held = (owners >= 0).any(axis=1)
        # A swap suspect's detections may go to two-view pairs: re-pairing them is the test.
        swap_steal = np.zeros(K, bool)
        if swap_rows is not None and any_true(swap_rows):
            swap_steal = steals & np.all((owners < 0) | swap_rows[np.maximum(owners, 0)], axis=1)
        lone_steal = np.zeros(K, bool)
        if lone_rows is not None and any_true(lone_rows):
            lone_steal = steals & (n_views >= 2) & np.all((owners < 0) | lone_rows[np.maximum(owners, 0)], axis=1)
            lone_steal = self._repeated(t, cand.positions_world, cand.covariances, owners, lone_steal)
        keep = ~self._explained(cand.positions_world, cand.covariances, t) & (
            ~uses_held | (steals & ((n_views >= 3) | swap_steal | lone_steal))
        )
        if any_true(swap_steal):
            one_sided = set() if size_suspects is None else set(size_suspects.tolist())
            for r in np.unique(owners[swap_steal & keep][owners[swap_steal & keep] >= 0]):
                users = keep & (owners == r).any(axis=1)
                # one of its detections found no new partner: the pair stands, unless its own boxes
                # disagree with its range (two drones, each seen by one camera, paired: the one
                # whose other view appeared takes its detection back, the other waits for its own)
                if np.count_nonzero(users) < 2 and int(r) not in one_sided:
                    keep &= ~users
        if not any_true(keep):
            return cand, self._start_followed(ripe, t, frame, events, assignments), removed
        removed[np.unique(owners[keep][owners[keep] >= 0])] = True
        heirs = self._ghost_heirs(cand.positions_world[keep], owners[keep], removed)
        for r in true_indices(removed):
            if size_suspects is not None and r in size_suspects:
                why = "ghost: its two views' boxes disagree with its range (two drones paired)"
            elif swap_rows is not None and swap_rows[r]:
                why = "ghost: its stereo pair is two drones crossed (pairing swap)"
            elif lone_rows is not None and lone_rows[r]:
                why = "ghost remnant: its one view pairs, repeatedly, with another camera's where it is not"
            else:
                why = "ghost: two of its views belong to a drone seen by three cameras"
            events.append(self._lifecycle.removal_event(r, why, t, frame))
            for a in assignments.values():
                a[a == self._st.tracks.ids[r]] = -1
        if any_true(removed):
            self._lifecycle.shelve(self._st.tracks.select(removed & (self._st.tracks.status != TENTATIVE)), t)
            self._st.tracks = self._st.tracks.select(~removed)
        pos, cov, det = cand.positions_world[keep], cand.covariances[keep], det[keep]
        if self._st.det_shift:
            cov = self._skew_inflated(pos, cov, det, leftovers)
        n = pos.shape[0]
        ids = np.arange(self._st.next_id, self._st.next_id + n, dtype=np.int64)
        self._st.next_id += n
        x = np.zeros((n, 6))
        x[:, :3] = pos
        P = np.zeros((n, 6, 6))
        P[:, :3, :3] = cov
        P[:, 3:, 3:] = np.eye(3) * self.config.init_speed_std_mps**2
        self._two_point_velocity(x, P, t)
        born = self._new_tracks(ids, x, P, filled(n, t), t, np.ones(n, np.int64))
        self._st.tracks = self._st.tracks.concat(born)
        for k, old_id in heirs.items():
            self._st.heir_of[int(ids[k])] = old_id
        for k in range(n):
            events.append(TrackEvent(t, frame, int(ids[k]), "born", f"{int((det[k] >= 0).sum())}-view stereo match"))
            for v in true_indices(det[k] >= 0):
                name = self._names[v]
                assignments[name][leftovers[v][det[k, v]]] = ids[k]
        return cand, n + self._start_followed(ripe, t, frame, events, assignments), removed

    def _repeated(
        self, t: float, positions: np.ndarray, covariances: np.ndarray, owners: np.ndarray, which: np.ndarray
    ) -> np.ndarray:
        """(K,) ``which`` where every one-view track a candidate takes a detection from has had,
        frame after frame for at least ``restore_repeat_s`` (s), candidates that fly like a
        drone: the first step no farther than ``max_speed_mps`` allows, each later one where the
        last two predict it (constant velocity, ``manoeuvre_accel_mps2`` of slack), within the
        χ²₃ gate of the points' covariances. A clutter point on the track's epipolar line pairs
        at another range each time, a drone's other view frame after frame at the drone."""
        keep_s = self.config.restore_repeat_s
        seen = {k: v for k, v in self._lone_seen.items() if t - v[-1][0] <= keep_s}
        out = np.zeros(which.size, bool)
        ids = self._st.tracks.ids
        now: dict[int, list] = {}
        for k in true_indices(which):
            point = (t, positions[k], covariances[k])
            ok = True
            for r in np.unique(owners[k][owners[k] >= 0]).tolist():
                tid = int(ids[r])
                chain = seen.get(tid, [])
                if chain and t > chain[-1][0] and self._flies_on(chain, point):
                    chain = chain[-2:] + [point] if len(chain) >= 2 else chain + [point]
                    start = self._lone_start.get(tid, chain[0][0])
                else:
                    chain, start = [point], t
                now[tid] = chain
                self._lone_start[tid] = start
                ok &= t - start >= keep_s
            out[k] = ok
        seen.update(now)
        self._lone_seen = seen
        self._lone_start = {k: v for k, v in self._lone_start.items() if k in seen}
        return out

    def _flies_on(self, chain: list, point: tuple) -> bool:
        """Whether candidate ``point`` ``(t s, X m, C m²)`` continues ``chain`` (its last one
        or two candidates) as a drone can fly."""
        t, X, C = point
        t2, X2, C2 = chain[-1]
        dt2 = t - t2
        if len(chain) == 1:
            diff, S = X - X2, C + C2
            allowance = self.config.max_speed_mps * dt2  # any velocity the drone may have
        else:
            t1, X1, C1 = chain[-2]
            ratio = dt2 / (t2 - t1)
            diff = X - (X2 + (X2 - X1) * ratio)
            S = C + C2 * (1.0 + ratio) ** 2 + C1 * ratio**2
            allowance = 0.5 * self.config.manoeuvre_accel_mps2 * dt2 * (dt2 + (t2 - t1))  # a velocity change
        dist = float(np.linalg.norm(diff))
        if dist <= allowance:
            return True
        diff = diff * (1.0 - allowance / dist)  # the part no admissible flight explains
        return bool(diff @ np.linalg.solve(S, diff) <= self._gate3)

    def _new_tracks(
        self, ids: np.ndarray, x: np.ndarray, P: np.ndarray, born_s: np.ndarray, t: float, hits: np.ndarray
    ) -> TrackTable:
        """Rows of new tentative tracks at states ``x (n, 6)``, ``P (n, 6, 6)``, last updated at
        ``t`` with stereo-hit histories ``hits``."""
        n = ids.size
        return TrackTable(
            ids=ids,
            x=x,
            P=P,
            status=filled(n, TENTATIVE, np.int8),
            born_s=born_s,
            last_update_s=filled(n, t),
            hits=hits,
            n_frames=np.ones(n, np.int64),
            short_streak=np.zeros(n, np.int64),
            single_streak=np.zeros(n, np.int64),
            q_scale=np.ones(n),
            swap_score=np.zeros(n),
            accel_mps2=np.zeros((n, 3)),
            accel_var=np.zeros(n),
            accel_in_mps2=np.zeros((n, 3)),
            accel_in_var=np.zeros(n),
            turn_info=np.zeros(n),
            turn_moment=np.zeros(n),
            turn_rate=np.zeros(n),
            last_views=np.zeros(n, np.int64),
            # the pair it was born from counts as its first hit, not as views
            # later hits may lean on: a ghost pair keeps one real view at most
            view_seen_s=filled((n, len(self._cameras)), -np.inf),
            **self._predictor.new_models(x, P),
        )

    def _follow_ambiguous(self, t: float, leftovers, contested, ideal_by_view, sizes):
        """Advance the deferred pair hypotheses (``tracker.deferred_initiation``) on this
        frame's pooled detections and start new ones from ambiguous pairs; returns the
        leftovers and contested lists without the detections they hold, and the ripe
        hypotheses (with frame detection indices), or None when nothing is deferred."""
        hyp = self._deferred
        active = hyp.active(int(np.count_nonzero(self._st.delivered)), self._st.view_shift is None)
        if not active and len(hyp) == 0:
            return None
        pooled_px = [None if idx is None else ideal_by_view[v][idx] for v, idx in enumerate(leftovers)]
        pooled_sizes = [None if idx is None else np.sqrt(sizes[v][idx].prod(axis=1)) for v, idx in enumerate(leftovers)]
        hyp.advance(t, pooled_px, pooled_sizes)
        ripe = hyp.ripe()
        used = hyp.held([0 if p is None else len(p) for p in pooled_px])
        for k in range(2):
            for v in np.unique(ripe["views"][:, k]).tolist():
                used[v][ripe["current"][ripe["views"][:, k] == v, k]] = True
        if active:
            for a, b, F in self._matcher.pairs:
                px_a, px_b = pooled_px[a], pooled_px[b]
                if px_a is None or px_b is None:
                    continue
                free_a = np.flatnonzero(~used[a] & (contested[a] < 0 if contested[a] is not None else True))
                free_b = np.flatnonzero(~used[b] & (contested[b] < 0 if contested[b] is not None else True))
                if free_a.size == 0 or free_b.size == 0:
                    continue
                # a free detection that may pair with a suspect's (contested) one is left to the
                # matcher: re-pairing the suspect is that frame's test
                free_a = self._not_partner_of_contested(a, b, F, free_a, pooled_px, contested, sizes, leftovers, 0)
                free_b = self._not_partner_of_contested(a, b, F, free_b, pooled_px, contested, sizes, leftovers, 1)
                if free_a.size == 0 or free_b.size == 0:
                    continue
                ia, ib = leftovers[a][free_a], leftovers[b][free_b]
                sa, sb = np.sqrt(sizes[a][ia].prod(axis=1)), np.sqrt(sizes[b][ib].prod(axis=1))
                ra, rb, _, cost = self._matcher.candidate_pairs(a, b, F, px_a[free_a], px_b[free_b], sa, sb)
                if ra.size == 0:
                    continue
                na, nb = np.bincount(ra, minlength=free_a.size), np.bincount(rb, minlength=free_b.size)
                ambiguous = (na[ra] >= 2) | (nb[rb] >= 2)
                n_rivalled = np.count_nonzero(na >= 2) + np.count_nonzero(nb >= 2)
                n_paired = np.count_nonzero(na) + np.count_nonzero(nb)
                if n_rivalled < _DENSE_MIN_RIVALLED or n_rivalled < _DENSE_RIVALLED_SHARE * n_paired:
                    continue  # a few rivals: the matcher's one-to-one choice and the ghost tests cope
                # every pair of a detection in an ambiguous pair competes
                ambiguous |= np.isin(ra, ra[ambiguous]) | np.isin(rb, rb[ambiguous])
                ra, rb, cost = ra[ambiguous], rb[ambiguous], cost[ambiguous]
                X, cov = self._matcher.triangulate_pairs(a, b, px_a[free_a[ra]], px_b[free_b[rb]])
                ok = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
                hyp.add(t, a, b, X[ok], cov[ok], free_a[ra[ok]], free_b[rb[ok]], cost[ok])
                used[a][free_a[ra]] = True
                used[b][free_b[rb]] = True
        dets = np.full((ripe["x"].shape[0], len(self._cameras)), -1, np.int64)
        for k in range(2):
            for r in range(dets.shape[0]):
                v = int(ripe["views"][r, k])
                dets[r, v] = leftovers[v][ripe["current"][r, k]]
        ripe["det"] = dets
        kept_left = [None if idx is None else idx[~used[v]] for v, idx in enumerate(leftovers)]
        kept_contested = [None if c is None else c[~used[v]] for v, c in enumerate(contested)]
        return kept_left, kept_contested, ripe

    def _not_partner_of_contested(
        self, a: int, b: int, F: np.ndarray, free: np.ndarray, pooled_px, contested, sizes, leftovers, side: int
    ) -> np.ndarray:
        """``free`` (pooled indices of view a if ``side`` is 0, else of b) without those that
        have an admissible partner among the other view's contested detections."""
        other = b if side == 0 else a
        if contested[other] is None or free.size == 0:
            return free
        held = np.flatnonzero(contested[other] >= 0)
        if held.size == 0:
            return free
        mine, theirs = pooled_px[a if side == 0 else b][free], pooled_px[other][held]
        s_mine = np.sqrt(sizes[a if side == 0 else b][leftovers[a if side == 0 else b][free]].prod(axis=1))
        s_theirs = np.sqrt(sizes[other][leftovers[other][held]].prod(axis=1))
        if side == 0:
            ri, _, _, _ = self._matcher.candidate_pairs(a, b, F, mine, theirs, s_mine, s_theirs)
        else:
            _, ri, _, _ = self._matcher.candidate_pairs(a, b, F, theirs, mine, s_theirs, s_mine)
        keep = np.ones(free.size, bool)
        keep[ri] = False
        return free[keep]

    def _start_followed(self, ripe, t: float, frame: int, events, assignments) -> int:
        """Start tentative tracks from ripe pair hypotheses; returns how many."""
        if ripe is None or ripe["x"].shape[0] == 0:
            return 0
        n = ripe["x"].shape[0]
        ids = np.arange(self._st.next_id, self._st.next_id + n, dtype=np.int64)
        self._st.next_id += n
        # the stereo hits it earned while followed: its birth and each update
        hits = (np.left_shift(1, np.minimum(ripe["updates"] + 1, self.config.confirm_window)) - 1).astype(np.int64)
        born = self._new_tracks(ids, ripe["x"].copy(), ripe["P"].copy(), ripe["born_s"].copy(), t, hits)
        self._st.tracks = self._st.tracks.concat(born)
        for k in range(n):
            events.append(
                TrackEvent(
                    t,
                    frame,
                    int(ids[k]),
                    "born",
                    f"2-view stereo pair, one of several, followed for {int(ripe['updates'][k])} frames",
                )
            )
            for v in true_indices(ripe["det"][k] >= 0):
                assignments[self._names[v]][ripe["det"][k, v]] = ids[k]
        return n

    def _ghost_heirs(self, positions: np.ndarray, owners: np.ndarray, removed: np.ndarray) -> dict[int, int]:
        """{new pair k: ID} of the confirmed tracks removed as ghosts whose detections the new
        pairs ``positions (n, 3)`` take (``owners (n, V)``: their rows, -1 none). A shared
        detection links a ghost to a new pair; the links within ``ghost_heir_max_dist_m`` are
        resolved one to one by least total distance, and a ghost keeps its heir only when that
        one is clearly the nearer: when a crossed pairing is undone soon after it was made, a
        ghost's state still sits near its own drone, whose new track takes the old ID."""
        tr = self._st.tracks
        k, v = np.nonzero(owners >= 0)
        if k.size == 0:
            return {}
        rows = owners[k, v]
        ok = removed[rows] & (tr.status[rows] != TENTATIVE)
        k, rows = k[ok], rows[ok]
        if k.size == 0:
            return {}
        dist = np.linalg.norm(positions[k] - tr.x[rows, :3], axis=1)
        cap = min(self.config.reacquire_max_dist_m, self.config.ghost_heir_max_dist_m)
        mk, mr = assign(k, rows, dist, miss_cost=cap)
        heirs = {}
        for a, b in zip(mk, mr):
            # only a clear heir: at least twice nearer than any other new pair the ghost links to
            # (two drones at one range leave their ghosts about as near to either)
            mine = dist[(k == a) & (rows == b)].min()
            others = dist[(rows == b) & (k != a)]
            if others.size == 0 or mine <= _HEIR_RATIO * others.min():
                heirs[int(a)] = int(tr.ids[b])
        return heirs

    def _skew_inflated(self, pos: np.ndarray, cov: np.ndarray, det: np.ndarray, leftovers) -> np.ndarray:
        """Triangulation covariances (n, 3, 3) of new pairs whose detections were exposed at
        different times, widened for the drone's unknown motion between them.

        The matcher triangulates as if the views were simultaneous; a drone moving at speed
        ``s`` over a skew ``Δt`` shifts one view by about ``f s Δt / Z`` px, which triangulation
        turns into a range error (amplified by range over baseline). Since a covariance of
        isotropic pixel noise scales with ``σ²``, the pair's covariance is scaled by
        ``(σ² + (f s Δt / Z)²) / σ²``, with ``s = 2 · init_speed_std_mps`` (the new track's own
        velocity prior, at 2 σ)."""
        n, V = det.shape
        times = filled((n, V), np.nan)
        for v in range(V):
            shift = self._st.det_shift.get(v)
            hit = det[:, v] >= 0
            if not any_true(hit):
                continue
            if shift is None:
                times[hit, v] = 0.0
            elif shift.size:
                times[hit, v] = shift[leftovers[v][det[hit, v]]]
        skew = np.nanmax(times, axis=1) - np.nanmin(times, axis=1)
        if not any_true(skew > 0):
            return cov
        focal = float(np.mean([c.focal_px for c in self._cameras]))
        depth = np.maximum(np.linalg.norm(pos - self._matcher.centre, axis=1), MIN_DEPTH_M)
        motion_px = focal * 2.0 * self.config.init_speed_std_mps * skew / depth
        sigma2 = float(self._camnoise.sigma2.max())
        return cov * (1.0 + motion_px * motion_px / sigma2)[:, None, None]

    def _two_point_velocity(self, x: np.ndarray, P: np.ndarray, t: float) -> None:
        """Start new tracks ``x (n, 6)``, ``P (n, 6, 6)`` (in place) with the velocity of two-point
        differencing where an earlier birth fits.

        A drone faster than the velocity prior (``init_speed_std_mps``) leaves its new track's
        gate before the track is confirmed, and is born again a frame later a few metres on.
        Births of the last ``two_point_window_s`` are kept; a new one within reach of an
        earlier one (``max_speed_mps`` × the interval plus 3 σ of both points; one to one, nearest
        first) starts with their difference quotient as its velocity and that quotient's
        covariance ``(C₁ + C₂) / Δt²`` plus an unmodelled 2 g over the interval."""
        keep_from = t - self.config.two_point_window_s
        pos_o, cov_o, t_o = self._st.recent_births
        live = t_o >= keep_from
        if not np.all(live):
            pos_o, cov_o, t_o = pos_o[live], cov_o[live], t_o[live]
        earlier = t_o < t
        if np.any(earlier) and x.shape[0]:
            po, co, to = pos_o[earlier], cov_o[earlier], t_o[earlier]
            dt = t - to  # (m,)
            diff = x[:, None, :3] - po[None]  # (n, m, 3)
            dist = np.linalg.norm(diff, axis=2)
            spread = np.sqrt(np.trace(P[:, :3, :3], axis1=1, axis2=2)[:, None] + np.trace(co, axis1=1, axis2=2)[None])
            reach = self.config.max_speed_mps * dt[None] + 3.0 * spread
            r, c = np.nonzero(dist <= reach)
            if r.size:
                mr, mc = assign(r, c, dist[r, c] / reach[r, c], miss_cost=1.0)
                for a, b in zip(mr, mc):
                    step = dt[b]
                    x[a, 3:] = diff[a, b] / step
                    slack = (self.config.manoeuvre_accel_mps2 * step) ** 2
                    P[a, 3:, 3:] = (P[a, :3, :3] + co[b]) / (step * step) + np.eye(3) * slack
                    P[a, :3, 3:] = P[a, 3:, :3] = P[a, :3, :3] / step  # the new point's error is in both
        self._st.recent_births = (
            np.concatenate([pos_o, x[:, :3]]),
            np.concatenate([cov_o, P[:, :3, :3]]),
            np.concatenate([t_o, filled(x.shape[0], t)]),
        )

    def _explained(self, positions: np.ndarray, covariances: np.ndarray, t: float) -> np.ndarray:
        """(K,) True where a candidate lies inside the 3D gate of a track observed this frame.

        Coasting tracks do not count: their covariance has grown, and a drone that really
        is there should get a track rather than wait for them to retire.
        """
        tr = self._st.tracks
        tr = tr.select(tr.last_update_s >= t) if len(tr) else tr
        K = positions.shape[0]
        if len(tr) == 0:
            return np.zeros(K, bool)
        P_pos = tr.P[:, :3, :3]
        trace_near = np.trace(P_pos, axis1=1, axis2=2)
        trace_cand = np.trace(covariances, axis1=1, axis2=2)
        spread = np.sqrt(self._gate3 * (trace_near.max() + trace_cand))
        tree = cKDTree(tr.x[:, :3])
        out = np.zeros(K, bool)
        cand, near = flat_neighbours(tree.query_ball_point(positions, spread))
        if near.size == 0:
            return out
        # d² = Δ' S⁻¹ Δ >= |Δ|² / λ_max(S) >= |Δ|² / tr(S): a pair beyond twice that bound
        # cannot gate (the factor 2 leaves room for round-off on a near-singular S)
        diff = tr.x[near, :3] - positions[cand]
        trace_S = trace_near[near] + trace_cand[cand]
        fits = np.einsum("ni,ni->n", diff, diff) <= 2.0 * self._gate3 * trace_S
        if not fits.all():
            cand, near, diff = cand[fits], near[fits], diff[fits]
        # one batched solve over the remaining pairs: the same LAPACK solve per matrix as a
        # call per candidate, without the per-call overhead
        S = P_pos[near] + covariances[cand]
        d2 = np.einsum("ni,ni->n", diff, np.linalg.solve(S, diff[..., None])[..., 0])
        out[cand[d2 < self._gate3]] = True
        return out


def flat_neighbours(lists) -> tuple[np.ndarray, np.ndarray]:
    """``cKDTree.query_ball_point``'s per-query lists as flat (query, neighbour) index pairs."""
    counts = np.fromiter(map(len, lists), dtype=np.intp, count=len(lists))
    near = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=int(counts.sum()))
    return np.repeat(np.arange(len(lists)), counts), near


def owner_of(idx: np.ndarray, owner_col: np.ndarray, assigned_col: np.ndarray) -> np.ndarray:
    """Post-lifecycle row holding each pooled detection ``idx`` of one view (-1: free)."""
    out = filled(idx.size, -1, dtype=np.int64)
    held = true_indices((assigned_col >= 0) & (owner_col >= 0))
    if held.size:
        lookup = dict(zip(assigned_col[held].tolist(), owner_col[held].tolist()))
        out = np.fromiter((lookup.get(int(i), -1) for i in idx), dtype=np.int64, count=idx.size)
    return out


def leftovers(views, n_cameras: int, track_dets: np.ndarray) -> list[np.ndarray | None]:
    """Per rig view: indices of detections no track took (None: camera absent this frame)."""
    out: list[np.ndarray | None] = [None] * n_cameras
    for v, dets, _ in views:
        taken = np.zeros(len(dets), bool)
        col = track_dets[:, v]
        taken[col[col >= 0]] = True
        out[v] = (~taken).nonzero()[0]
    return out
