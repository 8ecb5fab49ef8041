"""Shared helpers for the geometry tests: cameras built directly, independent of builders."""

from __future__ import annotations

import numpy as np

from geometry.camera import Camera


def rotation_from_euler(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """A proper rotation from three angles (rad), built independently of the code under test."""
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cx, sx = np.cos(roll), np.sin(roll)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


#: Camera looking along world +y with world z up (OpenCV axes: x right, y down, z forward).
R_LOOK_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def make_camera(dist: tuple[float, ...] = (), *, skew: float = 0.0, name: str = "cam") -> Camera:
    K = np.array([[900.0, skew, 640.0], [0.0, 920.0, 360.0], [0.0, 0.0, 1.0]])
    R = rotation_from_euler(0.1, -0.05, 0.02) @ R_LOOK_Y
    C = np.array([0.3, -2.0, 1.5])
    return Camera(name=name, width=1280, height=720, K=K, dist=np.array(dist), R=R, t=-R @ C, fps=30.0)


MODERATE_DIST = (-0.12, 0.03, 0.001, -0.0005, -0.004)


def points_in_front(rng: np.random.Generator, n: int) -> np.ndarray:
    """World points 5-30 m ahead of ``make_camera`` (which looks roughly along +y from y=-2)."""
    return np.column_stack([rng.uniform(-4, 4, n), rng.uniform(5, 30, n), rng.uniform(-1, 4, n)])
