"""Constant-velocity motion model in 3D: state layout, transition F and process noise Q,
and the estimates of a track's acceleration and turn rate that feed its prediction.

State ``[x, y, z, vx, vy, vz]`` (m, m/s, world frame). Process noise is the discrete
white-noise acceleration model (piecewise-constant acceleration over a step, Bar-Shalom,
Li & Kirubarajan 2001, §6.3.3): per axis ``Q = σa² [[dt⁴/4, dt³/2], [dt³/2, dt²]]``.

One model, three speeds of access, all the same formulas:

* :func:`cv_transition`, :func:`cv_process_noise` — one step, built at configuration time;
  ``Q`` is filterpy's ``Q_discrete_white_noise(dim=2, block_size=3, order_by_dim=False)``
  itself, so the reference and the model cannot drift apart (filterpy is loaded at the first
  ``Q``, and only its ``common/discretization.py``: see :func:`_q_discrete_white_noise`);
* :func:`cv_models` — the same pair cached and read-only, for a filter whose frame
  intervals repeat (a fixed-rate camera);
* :func:`cv_models_batched` and :func:`cv_predicted_position_covariance` — the hot paths
  (the smoother's per-row steps, threat and SAPIENT forecasts for every track), written
  out in numpy and tested against the two above.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np

#: the state's position and velocity slices
POSITION = slice(0, 3)
VELOCITY = slice(3, 6)


def cv_transition(dt_secs: float) -> np.ndarray:
    """Transition matrix F (6, 6) of the constant-velocity model over ``dt_secs``."""
    F = np.eye(6)
    F[0, 3] = F[1, 4] = F[2, 5] = dt_secs
    return F


def cv_process_noise(dt_secs: float, accel_std_mps2: float) -> np.ndarray:
    """Process noise Q (6, 6) for white acceleration of std ``accel_std_mps2`` per axis (m/s²)
    held constant over each step of ``dt_secs``: filterpy's ``Q_discrete_white_noise`` in the
    state order ``[x, y, z, vx, vy, vz]`` (``order_by_dim=False``). A new array each call; the
    unit-variance matrix behind it is built once per distinct step (``Q(σ) = σ² Q(1)``)."""
    return (accel_std_mps2 * accel_std_mps2) * _unit_process_noise(float(dt_secs))


@lru_cache(maxsize=1)
def _q_discrete_white_noise() -> Callable[..., np.ndarray]:
    """filterpy's ``Q_discrete_white_noise``, without running filterpy's package ``__init__``.

    ``import filterpy.common`` first executes ``filterpy/__init__.py``, which imports every
    subpackage (``kalman``, ``stats`` and through it ``scipy.stats``, ...): about two seconds
    at start-up, for one function. That function lives in ``filterpy/common/discretization.py``,
    which imports only numpy and ``scipy.linalg``; this loads that one file of the installed
    filterpy (found without importing the package) as a private module, so the code that
    builds ``Q`` is still filterpy's own. Where filterpy is already imported, or its files are
    not laid out that way (another version), the ordinary import is used."""
    if "filterpy.common" not in sys.modules:
        spec = importlib.util.find_spec("filterpy")
        roots = [] if spec is None or spec.submodule_search_locations is None else spec.submodule_search_locations
        for root in roots:
            path = Path(root) / "common" / "discretization.py"
            part = importlib.util.spec_from_file_location("_swarmtrack_filterpy_discretization", path)
            if not path.is_file() or part is None or part.loader is None:
                continue
            module = importlib.util.module_from_spec(part)
            part.loader.exec_module(module)
            function = getattr(module, "Q_discrete_white_noise", None)
            if callable(function):
                return function
    from filterpy.common import Q_discrete_white_noise

    return Q_discrete_white_noise


@lru_cache(maxsize=256)
def _unit_process_noise(dt_secs: float) -> np.ndarray:
    Q_discrete_white_noise = _q_discrete_white_noise()
    Q = np.asarray(
        Q_discrete_white_noise(dim=2, dt=dt_secs, var=1.0, block_size=3, order_by_dim=False), dtype=np.float64
    )
    Q.setflags(write=False)
    return Q


@lru_cache(maxsize=64)
def cv_models(dt_secs: float, accel_std_mps2: float) -> tuple[np.ndarray, np.ndarray]:
    """``(cv_transition(dt_secs), cv_process_noise(dt_secs, accel_std_mps2))``, cached and
    read-only: frame intervals repeat, so a filter asks for the same pair again and again."""
    F, Q = cv_transition(dt_secs), cv_process_noise(dt_secs, accel_std_mps2)
    F.setflags(write=False)
    Q.setflags(write=False)
    return F, Q


def cv_models_batched(dt_s: np.ndarray, accel_std_mps2: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F and Q (K, 6, 6) of K steps at once: ``dt_s (K,)`` s, ``accel_std_mps2`` one level for
    all steps or ``(K,)`` per step (m/s²). The formulas of :func:`cv_transition` and
    :func:`cv_process_noise`, written out so that K steps cost a few numpy calls."""
    dt_s = np.asarray(dt_s, dtype=np.float64)
    K = dt_s.shape[0]
    F = np.broadcast_to(np.eye(6), (K, 6, 6)).copy()
    Q = np.zeros((K, 6, 6))
    var = np.square(np.asarray(accel_std_mps2, dtype=np.float64))
    dt2 = dt_s * dt_s
    q_pp, q_pv, q_vv = 0.25 * dt2 * dt2 * var, 0.5 * dt2 * dt_s * var, dt2 * var  # σ² [dt⁴/4, dt³/2, dt²]
    for axis in range(3):
        p, v = axis, axis + 3
        F[:, p, v] = dt_s
        Q[:, p, p], Q[:, p, v], Q[:, v, p], Q[:, v, v] = q_pp, q_pv, q_pv, q_vv
    return F, Q


def cv_predicted_position_covariance(
    covariances: np.ndarray, dt_s: np.ndarray, accel_std_mps2: float | np.ndarray
) -> np.ndarray:
    """Position block (N, 3, 3) of ``F P F' + Q`` for each track's own horizon.

    ``covariances (N, 6, 6)``, ``dt_s (N,)`` s (≥ 0), ``accel_std_mps2`` one level or ``(N,)``
    per track (m/s²). Written out for the CV model:
    ``P_pp + t (P_pv + P_vp) + t² P_vv + σ² t⁴/4 I`` (m²).
    """
    t = np.asarray(dt_s, dtype=np.float64)[:, None, None]
    Ppp, Ppv, Pvv = covariances[:, :3, :3], covariances[:, :3, 3:], covariances[:, 3:, 3:]
    sigma = np.asarray(accel_std_mps2, dtype=np.float64)
    q = (sigma[:, None, None] if sigma.ndim else sigma) ** 2 * t**4 / 4.0
    return Ppp + t * (Ppv + np.swapaxes(Ppv, 1, 2)) + t * t * Pvv + q * np.eye(3)


_ONES3 = np.ones(3)


#: Evidence an acceleration estimate needs before it is fed as an input: its power beyond
#: this many noise variances (``shrunk_acceleration``).
ACCEL_EVIDENCE_K = 3.0
#: The same for a turn-rate estimate, in units of its variance (``shrunk_turn_rate``).
TURN_EVIDENCE_K = 4.0


def shrunk_acceleration(mean_mps2: np.ndarray, var_m2s4: np.ndarray, *, with_power: bool = False):
    """Shrunk acceleration estimates and their error variances, batched over tracks.

    ``mean_mps2 (N, 3)`` is a noisy estimate ``m`` of an acceleration (world, m/s²) whose
    noise has total variance ``var_m2s4 (N,)`` (summed over the axes, m²/s⁴). The
    acceleration's own power is estimated by moments, ``τ² = max(|m|² - var, 0)``, and
    ``m`` is shrunk by ``τ² / |m|²`` with ``τ² = max(|m|² - k var, 0)``, ``k =
    ACCEL_EVIDENCE_K``: noise alone (``|m|² ~ var χ²₃ / 3``) passes ``k = 3`` on 3 % of
    frames, so a straight flight gets no input, and a sustained manoeuvre passes through.
    (``k = 1``, plain James–Stein, let a third of noise-only estimates through: fed back as a
    known input, a poorly measured range velocity's noise became a spurious manoeuvre.)
    Returns the shrunk ``(N, 3)`` estimates and their error variance per axis ``(N,)``, the
    Gaussian posterior's ``shrink · var / 3`` (and ``τ² (N,)``, m²/s⁴, with ``with_power``).
    """
    n2 = np.square(mean_mps2) @ _ONES3
    power = np.maximum(n2 - ACCEL_EVIDENCE_K * var_m2s4, 0.0)
    shrink = power / np.maximum(n2, 1e-300)
    out = mean_mps2 * shrink[:, None], shrink * var_m2s4 * (1.0 / 3.0)
    return (*out, power) if with_power else out


@lru_cache(maxsize=64)
def acceleration_input(dt_secs: float) -> tuple[np.ndarray, np.ndarray]:
    """How a known acceleration input ``a`` (world, m/s²) held over ``dt_secs`` enters a CV
    prediction of ``[position, velocity]``: ``x += gain · a[[0, 1, 2, 0, 1, 2]]`` with
    ``gain = [dt²/2 (×3), dt (×3)]`` (6,), and an input error of variance ``σ²`` per axis
    (uncorrelated between axes) adds ``σ² · spread`` to ``P``, ``spread = G G'`` (6, 6) with
    ``G = [dt²/2 I; dt I]``. Cached (frame intervals repeat); read-only arrays.
    """
    g = np.array([0.5 * dt_secs * dt_secs, dt_secs])
    gain = np.repeat(g, 3)
    spread = np.kron(np.outer(g, g), np.eye(3))
    gain.setflags(write=False)
    spread.setflags(write=False)
    return gain, spread


def turn_rate_evidence(
    velocity_mps: np.ndarray,
    sample_mps2: np.ndarray,
    cov_xx: np.ndarray,
    cov_yy: np.ndarray,
    cov_xy: np.ndarray,
    *,
    scale: float = 1.0,
    regulariser: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """One frame's evidence about each track's horizontal turn rate ``ω`` (rad/s, about +z).

    A coordinated turn accelerates a drone by ``a = ω h`` with ``h = ẑ × v = (-v_y, v_x)``
    (horizontal, m/s). Given this frame's acceleration sample ``a (N, 3)`` (m/s², world)
    whose horizontal components have noise covariance ``C = [[xx, xy], [xy, yy]] / scale``
    (entries ``(N,)``; ``C`` in m²/s⁴), the weighted least-squares evidence is the pair
    ``(hᵀ C⁻¹ h, hᵀ C⁻¹ a_h)`` (s², s): ``ω̂ = Σ hᵀC⁻¹a_h / Σ hᵀC⁻¹h`` over frames, with
    variance ``1 / Σ hᵀC⁻¹h`` (rad²/s²). ``C`` weighs the directions by how well they are
    measured, so a far drone's turn is read off its well-observed cross-range motion, not
    its noisy range. ``regulariser`` (m²/s⁴) is added to the diagonal of ``C`` so a
    singular ``C`` (a track not updated) stays invertible.
    """
    vx, vy = velocity_mps[:, 0], velocity_mps[:, 1]
    reg = regulariser * scale
    c00, c11 = cov_xx + reg, cov_yy + reg
    inv_det = scale / (c00 * c11 - cov_xy * cov_xy)
    u0 = (vy * c11 + vx * cov_xy) * inv_det  # -(C⁻¹ h)[0]
    u1 = (vy * cov_xy + vx * c00) * inv_det  # (C⁻¹ h)[1]
    return u1 * vx + u0 * vy, u1 * sample_mps2[:, 1] - u0 * sample_mps2[:, 0]


def shrunk_turn_rate(info_s2: np.ndarray, moment_s: np.ndarray, max_rate_radps: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn-rate estimates ``(N,)`` rad/s from accumulated evidence (see
    :func:`turn_rate_evidence`): ``ω̂ = moment / info`` clipped to ``±max_rate_radps``,
    shrunk like :func:`shrunk_acceleration` by ``max(1 - k var / ω̂², 0)`` (``var = 1 /
    info``, ``k = TURN_EVIDENCE_K``: a turn must stand two standard errors out, which noise
    alone does on 5 % of frames) so that noise feeds no turn; and their error variance
    ``shrink · var`` (rad²/s²). No evidence (``info = 0``) gives 0 and 0."""
    inv = 1.0 / (info_s2 + 1e-300)
    w = np.minimum(np.maximum(moment_s * inv, -max_rate_radps), max_rate_radps)
    z2 = info_s2 * (w * w)  # ω̂² / var
    shrink = np.maximum(z2 - TURN_EVIDENCE_K, 0.0) / np.maximum(z2, 1e-300)
    return w * shrink, shrink * inv
