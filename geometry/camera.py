"""One calibrated pinhole camera with OpenCV lens distortion.

Conventions (docs/architecture.md): world frame right-handed, z up, metres. The camera
frame is OpenCV's (x right, y down, z forward) with ``x_cam = R @ X_world + t`` and the
centre ``C = -R.T @ t``. "Raw" pixels are as recorded (lens distortion applied);
"ideal" pixels are undistorted pinhole pixels in the same ``K``.

Everything here is vectorised numpy; OpenCV is called only when the camera has a
non-zero distortion vector. The matrices the per-frame calls need (projection,
centre, ``K`` inverse, Rodrigues vector) are computed once in ``__post_init__``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from geometry.errors import InputError

#: Distortion vector lengths OpenCV accepts (0 = no distortion).
DIST_LENGTHS = (0, 4, 5, 8, 12, 14)
#: Lens models: ``opencv`` (Brown-Conrady radial-tangential with the rational, thin-prism
#: and tilt terms, ``cv2.projectPoints``) and ``fisheye`` (Kannala-Brandt equidistant,
#: ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``,
#: ``cv2.fisheye.projectPoints``; ``dist`` is ``[k1, k2, k3, k4]``).
DIST_MODELS = ("opencv", "fisheye")
#: Distortion vector lengths per lens model.
MODEL_DIST_LENGTHS = {"opencv": DIST_LENGTHS, "fisheye": (0, 4)}

_K_ROW2_TOL = 1e-9
_ROTATION_TOL = 1e-6
_K_MAX_COND = 1e12
# cv2.undistortPoints runs a fixed 5 iterations by default, which leaves visible error
# near the corners with strong distortion; iterate to convergence instead.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)


def _frozen_array(value: object, field: str, shape: tuple[int, ...] | None) -> np.ndarray:
    """Return ``value`` as a read-only float64 copy, checking shape and finiteness."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{field}: expected an array of numbers, got {value!r}") from err
    if shape is not None and arr.shape != shape:
        raise InputError(f"{field}: must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{field}: must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _positive_int(value: object, field: str) -> int:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if isinstance(value, float) and value.is_integer():
        ok = True  # JSON writers sometimes emit 1920.0
    if not ok or value <= 0:  # type: ignore[operator]
        raise InputError(f"{field}: must be a positive integer, got {value!r}")
    return int(value)  # type: ignore[call-overload]


def _finite_seconds(value: object, field: str) -> float:
    """``value`` as a float number of seconds; a bool, non-number or non-finite is an error."""
    seconds = math.nan
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_)):
        try:
            seconds = float(value)
        except OverflowError:  # an int beyond float range
            pass
    if not math.isfinite(seconds):
        raise InputError(f"{field}: must be a finite number of seconds, got {value!r}")
    return seconds


def _check_K(K: np.ndarray) -> None:
    if np.max(np.abs(K[2] - (0.0, 0.0, 1.0))) > _K_ROW2_TOL:
        raise InputError(f"K: last row must be [0, 0, 1], got {K[2].tolist()}")
    det = float(np.linalg.det(K))
    if det == 0.0 or np.linalg.cond(K) > _K_MAX_COND:
        raise InputError(f"K: singular matrix (det={det:g})")


def _check_R(R: np.ndarray) -> None:
    err = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if err > _ROTATION_TOL:
        raise InputError(f"R: not orthonormal (max |R R^T - I| = {err:.3g}, tolerance {_ROTATION_TOL:g})")
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > _ROTATION_TOL:
        raise InputError(f"R: not a rotation (det = {det:.6g}, expected +1)")


def _points(points: np.ndarray, dim: int, name: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got {pts.shape}")
    return pts


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera: intrinsics ``K``, distortion ``dist``, pose ``R, t``.

    Parameters
    ----------
    name : str
        Camera name as used in rig.json and detections.csv.
    width, height : int
        Image size in pixels.
    K : (3, 3) float
        Intrinsic matrix (pixels); last row ``[0, 0, 1]``; may carry skew ``K[0, 1]``.
    dist : (k,) float
        OpenCV distortion ``[k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]]``,
        ``k`` in {0, 4, 5, 8, 12, 14}; empty (or all zero) means no distortion.
    R : (3, 3) float
        World-to-camera rotation, ``det(R) = +1``.
    t : (3,) float
        World-to-camera translation (m): ``x_cam = R @ X_world + t``.
    fps : float or None
        Frame rate of this camera, if known.
    time_offset_s : float
        Seconds added to this camera's recorded times (detections.csv ``time`` and
        ``t_obs``) to bring them onto the rig's common clock; 0 for a synchronised rig.
    dist_model : str
        Lens model of ``dist`` (:data:`DIST_MODELS`): ``"opencv"`` (default) or
        ``"fisheye"`` (Kannala-Brandt ``[k1, k2, k3, k4]``; a fisheye camera always
        distorts, even with all-zero coefficients: it is then equidistant, not pinhole).

    Raises
    ------
    InputError
        Any field malformed; the message starts with the field name, e.g.
        ``"K: singular matrix (det=0)"``.

    Notes
    -----
    Arrays are stored as read-only float64 copies. Equality compares every field
    exactly; cameras are not hashable.
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    fps: float | None = None
    time_offset_s: float = 0.0
    dist_model: str = "opencv"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"name: must be a non-empty string, got {self.name!r}")
        put = object.__setattr__
        put(self, "width", _positive_int(self.width, "width"))
        put(self, "height", _positive_int(self.height, "height"))
        K = _frozen_array(self.K, "K", (3, 3))
        _check_K(K)
        dist = _frozen_array([] if self.dist is None else self.dist, "dist", None)
        if dist.ndim > 1 and max(dist.shape) == dist.size:
            dist = dist.ravel()  # OpenCV calibration returns (1, k)
            dist.setflags(write=False)
        if self.dist_model not in DIST_MODELS:
            raise InputError(f"dist_model: unknown distortion model {self.dist_model!r}; expected one of {DIST_MODELS}")
        lengths = MODEL_DIST_LENGTHS[self.dist_model]
        if dist.ndim != 1 or dist.size not in lengths:
            model = "" if self.dist_model == "opencv" else f" for the {self.dist_model} model"
            raise InputError(f"dist: length must be one of {lengths}{model}, got shape {dist.shape}")
        R = _frozen_array(self.R, "R", (3, 3))
        _check_R(R)
        t = _frozen_array(self.t, "t", (3,))
        put(self, "K", K)
        put(self, "dist", dist)
        put(self, "R", R)
        put(self, "t", t)
        if self.fps is not None:
            fps = self.fps
            if (
                isinstance(fps, bool)
                or not isinstance(fps, (int, float, np.number))
                or not np.isfinite(fps)
                or fps <= 0
            ):
                raise InputError(f"fps: must be a positive number or null, got {fps!r}")
            put(self, "fps", float(fps))
        put(self, "time_offset_s", _finite_seconds(self.time_offset_s, "time_offset_s"))
        self._cache_derived()

    def _cache_derived(self) -> None:
        put = object.__setattr__
        K, R, t = self.K, self.R, self.t
        P = K @ np.hstack([R, t[:, None]])  # P = K [R | t]
        center = -R.T @ t  # C = -R^T t
        K_inv = np.linalg.inv(K)
        world_from_pixel = R.T @ K_inv  # ray direction d_world = R^T K^-1 [u, v, 1]
        jac_KR = P[:2, :3].copy()  # K[:2] @ R, reused by project_ideal_jacobian
        for arr in (P, center, K_inv, world_from_pixel, jac_KR):
            arr.setflags(write=False)
        put(self, "_P", P)
        put(self, "_M_T", np.ascontiguousarray(P[:, :3].T))
        put(self, "_p4", P[:, 3].copy())
        put(self, "_center", center)
        put(self, "_K_inv", K_inv)
        put(self, "_world_from_pixel", world_from_pixel)
        put(self, "_jac_KR", jac_KR)
        put(self, "_has_dist", self.dist_model == "fisheye" or bool(np.any(self.dist != 0.0)))
        put(self, "_rvec", cv2.Rodrigues(R)[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            self.name == other.name
            and self.width == other.width
            and self.height == other.height
            and self.fps == other.fps
            and self.time_offset_s == other.time_offset_s
            and self.dist_model == other.dist_model
            and all(np.array_equal(getattr(self, f), getattr(other, f)) for f in ("K", "dist", "R", "t"))
        )

    __hash__ = None  # type: ignore[assignment]

    # ----------------------------------------------------------------- derived values
    @property
    def center_world(self) -> np.ndarray:
        """(3,) camera centre in the world frame (m), ``C = -R.T @ t`` (read-only)."""
        return self._center  # type: ignore[attr-defined]

    @property
    def projection(self) -> np.ndarray:
        """(3, 4) projection ``K [R | t]`` from world points to ideal pixels (read-only)."""
        return self._P  # type: ignore[attr-defined]

    @property
    def K_inv(self) -> np.ndarray:
        """(3, 3) inverse of ``K`` (read-only)."""
        return self._K_inv  # type: ignore[attr-defined]

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return self._has_dist  # type: ignore[attr-defined]

    @property
    def focal_px(self) -> float:
        """Mean focal length ``(fx + fy) / 2`` in pixels."""
        return 0.5 * float(self.K[0, 0] + self.K[1, 1])

    # ----------------------------------------------------------------- projection
    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """World points (N, 3) in m to camera-frame points (N, 3): ``R @ X + t``."""
        X = _points(points_world, 3, "points_world")
        return X @ self.R.T + self.t

    def project_ideal(self, points_world: np.ndarray) -> np.ndarray:
        """Project world points (N, 3) to ideal (undistorted) pixels (N, 2).

        ``[u, v, 1] ~ K (R X + t)``. Points behind the camera are projected all the
        same (the sign flips through the divide); use :meth:`is_visible` to filter.
        """
        X = _points(points_world, 3, "points_world")
        p = X @ self._M_T + self._p4  # type: ignore[attr-defined]
        return p[:, :2] / p[:, 2:3]

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Project world points (N, 3) to raw pixels (N, 2), lens distortion applied.

        Uses ``cv2.projectPoints`` when the camera has distortion, otherwise equals
        :meth:`project_ideal`. Points behind the camera are projected regardless;
        callers filter with :meth:`is_visible`.
        """
        X = _points(points_world, 3, "points_world")
        if not self.has_distortion or X.shape[0] == 0:
            return self.project_ideal(X)
        if self.dist_model == "fisheye":
            return self._project_fisheye(X)
        px, _ = cv2.projectPoints(X.reshape(-1, 1, 3), self._rvec, self.t, self.K, self.dist)  # type: ignore[attr-defined]
        return px.reshape(-1, 2)

    def _project_fisheye(self, X: np.ndarray) -> np.ndarray:
        """Raw pixels of world points (N, 3) through the Kannala-Brandt lens.

        ``cv2.fisheye.projectPoints`` takes the skew as ``alpha = K[0, 1] / fx``.
        """
        D = np.zeros(4) if self.dist.size == 0 else self.dist
        alpha = float(self.K[0, 1] / self.K[0, 0])
        px, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), self._rvec, self.t, self.K, D, alpha=alpha)  # type: ignore[attr-defined]
        return px.reshape(-1, 2)

    def project_ideal_jacobian(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ideal pixels, their Jacobian w.r.t. the world point, and depth.

        Returns
        -------
        ideal_px : (N, 2) ideal pixels.
        jacobian : (N, 2, 3) ``d(ideal_px) / d(X_world)`` in px/m.
        depth_m : (N,) camera-frame z (m); non-positive means behind the camera.

        Notes
        -----
        With ``p = K (R X + t)`` and ``z = p_3`` (since ``K[2] = [0, 0, 1]``),
        ``u = p_1 / z`` gives ``du/dX = (K_1 R - u R_3) / z``; this is the classic
        ``[[fx/z, s/z, -(fx x + s y)/z^2], [0, fy/z, -fy y/z^2]] @ R`` including skew.
        """
        X = _points(points_world, 3, "points_world")
        p = X @ self._M_T + self._p4  # type: ignore[attr-defined]
        z = p[:, 2]
        uv = p[:, :2] / z[:, None]
        # J = (K[:2] R - uv (x) R[2]) / z
        J = (self._jac_KR[None, :, :] - uv[:, :, None] * self.R[2][None, None, :]) / z[:, None, None]  # type: ignore[attr-defined]
        return uv, J, z

    def undistort(self, pixels_raw: np.ndarray) -> np.ndarray:
        """Raw pixels (N, 2) to ideal pixels (N, 2); a copy when there is no distortion.

        ``cv2.undistortPoints(..., P=K)`` iterated to convergence (30 iterations or
        1e-10 px), so a project/undistort round trip agrees with ``project_ideal``.
        """
        px = _points(pixels_raw, 2, "pixels_raw")
        if not self.has_distortion or px.shape[0] == 0:
            return px.copy()
        if self.dist_model == "fisheye":
            return self._undistort_fisheye(px)
        out = cv2.undistortPoints(
            np.ascontiguousarray(px).reshape(-1, 1, 2), self.K, self.dist, P=self.K, criteria=_UNDISTORT_CRITERIA
        )
        return out.reshape(-1, 2)

    def _undistort_fisheye(self, px: np.ndarray) -> np.ndarray:
        """Raw pixels (N, 2) to ideal pixels through the inverse Kannala-Brandt lens.

        ``cv2.fisheye.undistortPoints`` ignores the skew of ``K``; the normalised points
        are taken from it and mapped to pixels here with the full ``K`` (skew included).
        """
        D = np.zeros(4) if self.dist.size == 0 else self.dist
        alpha = float(self.K[0, 1] / self.K[0, 0])
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        # remove the skew first: u = fx (xd + alpha yd) + cx, v = fy yd + cy
        yd = (px[:, 1] - cy) / fy
        xd = (px[:, 0] - cx) / fx - alpha * yd
        K_plain = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        norm = cv2.fisheye.undistortPoints(
            np.ascontiguousarray(np.column_stack([xd, yd])).reshape(-1, 1, 2),
            K_plain,
            D,
            criteria=_UNDISTORT_CRITERIA,
        ).reshape(-1, 2)
        return norm @ self.K[:2, :2].T + self.K[:2, 2]

    def rays(self, pixels_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project raw pixels (N, 2) to world rays.

        Returns
        -------
        origin_world : (3,) the camera centre (m).
        directions_world : (N, 3) unit vectors in the world frame, pointing forward.
        """
        ideal = self.undistort(pixels_raw)
        d = ideal @ self._world_from_pixel[:, :2].T + self._world_from_pixel[:, 2]  # type: ignore[attr-defined]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self._center.copy(), d  # type: ignore[attr-defined]

    def is_visible(self, points_world: np.ndarray, *, margin_px: float = 0.0) -> np.ndarray:
        """(N,) bool: in front of the camera and inside the image.

        A point is inside when its raw pixel ``(u, v)`` satisfies
        ``margin_px <= u <= width - margin_px`` and likewise for ``v`` (pixel
        coordinates span ``[0, width] x [0, height]``). A positive margin shrinks the
        accepted area.
        """
        X = _points(points_world, 3, "points_world")
        z = X @ self.R[2] + self.t[2]
        front = z > 0
        px = self.project(X)
        with np.errstate(invalid="ignore"):
            inside = (
                (px[:, 0] >= margin_px)
                & (px[:, 0] <= self.width - margin_px)
                & (px[:, 1] >= margin_px)
                & (px[:, 1] <= self.height - margin_px)
            )
        return front & inside
