"""What every role of the tracker reads and never changes: the rig, the settings and what
follows from them (gates, the stereo matcher, the batched projector, which motion model).

``Role`` is the base of the pipeline's parts (``tracker.prediction``,
``tracker.data_association``, ``tracker.update``, ...): each holds the context's facts under
the names it uses, and the one ``TrackerState`` they share.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from geometry.rig import Rig
from tracker.config import TrackerConfig
from tracker.measurement import RigProjector
from tracker.state import TrackerState
from tracker.swap import SWAP_DRIFT
from tracker.views import LeftoverMatcher


class TrackerContext:
    """Fixed facts of one tracker: the rig's cameras (in rig order, index = view), the
    χ² gates of 2-, 3- and 6-D innovations, the leftover matcher and the motion model's
    switches (``imm`` settings or None for the CV filter; ``adaptive``, ``accel_input``,
    ``turn_input``)."""

    def __init__(self, rig: Rig, config: TrackerConfig) -> None:
        cfg = self.config = config
        self.rig = rig
        self.cameras = tuple(rig.cameras)
        self.names = tuple(rig.names)
        V = len(self.cameras)
        self.gate2, self.gate3, self.gate6 = cfg.gate_chi2(2), cfg.gate_chi2(3), cfg.gate_chi2(6)
        self.view_bits = 1 << np.arange(V, dtype=np.int64)
        self.view_index = np.arange(V, dtype=np.int64)
        # camera index of a one-bit view mask (a table while masks are small)
        self._bit_table = np.full(1 << V, -1, np.int64) if V <= 16 else None
        if self._bit_table is not None:
            self._bit_table[1 << self.view_index] = self.view_index
        self.projector = RigProjector(self.cameras)
        self.camera_centres = np.stack([c.center_world for c in self.cameras])  # (V, 3) m
        # a drone nobody sees may manoeuvre: its re-acquisition gate grows at this level (m/s²)
        assert cfg.accel_std_mps2 is not None  # TrackerConfig.__post_init__ sets the motion model's default
        self.unseen_accel_mps2 = max(cfg.accel_std_mps2, cfg.one_view_accel_mps2)
        self.matcher = LeftoverMatcher(
            self.cameras,
            pixel_sigma_px=cfg.initial_pixel_sigma_px,
            gate_sigmas=cfg.epipolar_gate_sigmas,
            min_range_m=cfg.min_range_m,
            max_range_m=cfg.max_range_m,
            size_ratio_sigma=cfg.size_ratio_sigma,
            size_range_m=(cfg.min_drone_size_m, cfg.max_drone_size_m),
        )
        self.pair_F = {(a, b): F for a, b, F in self.matcher.pairs}
        self.size_cue = cfg.size_ratio_sigma > 0
        # squared box-size ratio beyond which a pair's size evidence may exceed the swap drift
        self.size_q_limit = math.exp(4.0 * math.sqrt(SWAP_DRIFT) * cfg.size_ratio_sigma)
        self.imm = replace(cfg.imm, cv_accel_std_mps2=cfg.accel_std_mps2) if cfg.motion == "imm" else None
        self.adaptive = self.imm is None and cfg.adaptive_max_scale > 1.0
        self.accel_input = self.adaptive and cfg.accel_tau_s > 0
        self.turn_input = self.accel_input and cfg.turn_tau_s > 0

    def view_of_bit(self, masks: np.ndarray) -> np.ndarray:
        """Camera index of each one-bit view mask."""
        if self._bit_table is not None:
            return self._bit_table[masks]
        return np.log2(masks).astype(np.int64)


class Role:
    """A part of the per-frame pipeline, over the shared ``state``."""

    def __init__(self, ctx: TrackerContext, state: TrackerState) -> None:
        self.config = ctx.config
        self._st = state
        self._cameras, self._names = ctx.cameras, ctx.names
        self._gate2, self._gate3, self._gate6 = ctx.gate2, ctx.gate3, ctx.gate6
        self._view_bits, self._view_index, self._view_of_bit = ctx.view_bits, ctx.view_index, ctx.view_of_bit
        self._projector, self._camera_centres, self._matcher = ctx.projector, ctx.camera_centres, ctx.matcher
        self._imm, self._adaptive = ctx.imm, ctx.adaptive
        self._accel_input, self._turn_input = ctx.accel_input, ctx.turn_input
