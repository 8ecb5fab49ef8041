"""Constant-velocity motion model in 3D: state layout, transition F and process noise Q.

State ``[x, y, z, vx, vy, vz]`` (m, m/s, world frame). Process noise is the discrete
white-noise acceleration model (piecewise-constant acceleration over a step, Bar-Shalom,
Li & Kirubarajan 2001, §6.3.3): per axis ``Q = σa² [[dt⁴/4, dt³/2], [dt³/2, dt²]]``, the
same matrix filterpy's ``Q_discrete_white_noise(dim=2, block_size=3, order_by_dim=False)``
builds (a test checks it).
"""

from __future__ import annotations

import numpy as np


def cv_transition(dt_secs: float) -> np.ndarray:
    """Transition matrix F (6, 6) of the constant-velocity model over ``dt_secs``."""
    F = np.eye(6)
    F[0, 3] = F[1, 4] = F[2, 5] = dt_secs
    return F


def cv_process_noise(dt_secs: float, accel_std_mps2: float) -> np.ndarray:
    """Process noise Q (6, 6) for white acceleration of std ``accel_std_mps2`` per axis."""
    var = accel_std_mps2 * accel_std_mps2
    dt2 = dt_secs * dt_secs
    q_pp, q_pv, q_vv = 0.25 * dt2 * dt2 * var, 0.5 * dt2 * dt_secs * var, dt2 * var
    Q = np.zeros((6, 6))
    for axis in range(3):
        p, v = axis, axis + 3
        Q[p, p], Q[p, v], Q[v, p], Q[v, v] = q_pp, q_pv, q_pv, q_vv
    return Q
