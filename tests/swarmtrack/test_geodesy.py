"""swarmtrack.geodesy: pymap3d's ENU <-> WGS84 against the former hand-written tangent plane, an
independent ECEF implementation, and round trips; bad origins are one-line errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geometry.errors import InputError
from swarmtrack import geodesy

ORIGIN = geodesy.GeodeticOrigin(51.5, -1.25, 80.0)


def _former_tangent_plane(points_m: np.ndarray, origin: geodesy.GeodeticOrigin) -> np.ndarray:
    """The conversion sapient.py had before pymap3d (kept here as the reference of 'the current results')."""
    m_lat, m_lon = geodesy.metres_per_degree(origin)
    p = np.asarray(points_m, float)
    return np.stack([origin.lat_deg + p[:, 1] / m_lat, origin.lon_deg + p[:, 0] / m_lon, origin.alt_m + p[:, 2]], 1)


def _ecef(lat_deg, lon_deg, h):
    a, e2 = geodesy.WGS84_A_M, geodesy.WGS84_E2
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    N = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.stack(
        [(N + h) * np.cos(lat) * np.cos(lon), (N + h) * np.cos(lat) * np.sin(lon), (N * (1 - e2) + h) * np.sin(lat)],
        axis=-1,
    )


def _independent_geodetic_to_enu(geo: np.ndarray, origin: geodesy.GeodeticOrigin) -> np.ndarray:
    """ECEF difference rotated into the origin's ENU axes (Hofmann-Wellenhof, GNSS, ch. 10)."""
    d = _ecef(geo[:, 0], geo[:, 1], geo[:, 2]) - _ecef(origin.lat_deg, origin.lon_deg, origin.alt_m)
    lat, lon = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    R = np.array(
        [
            [-math.sin(lon), math.cos(lon), 0.0],
            [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)],
            [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)],
        ]
    )
    return d @ R.T


def test_pymap3d_agrees_with_the_former_tangent_plane_within_the_curvature_term():
    rng = np.random.default_rng(2)
    enu = rng.uniform(-1000, 1000, size=(500, 3))
    new = geodesy.enu_to_geodetic(enu, ORIGIN)
    old = _former_tangent_plane(enu, ORIGIN)
    m_lat, m_lon = geodesy.metres_per_degree(ORIGIN)
    d2 = (enu[:, :2] ** 2).sum(axis=1)
    R = 6.37e6
    # the flat plane rises above the curved earth by d^2/2R (8 cm at 1 km), which the old one
    # left out of the height; horizontally it scaled offsets at the origin's height, not the
    # point's (a relative error u/R) and ignored the meridians' convergence (~d^2/R):
    # nothing else may differ
    assert np.all(np.abs((new[:, 2] - old[:, 2]) - d2 / (2 * R)) < 0.003)
    bound = (np.abs(enu[:, 2]) * d2**0.5 + d2) / R + 0.001
    assert np.all(np.abs(new[:, 0] - old[:, 0]) * m_lat < bound)
    assert np.all(np.abs(new[:, 1] - old[:, 1]) * m_lon < bound)
    assert np.median(np.abs(new[:, 0] - old[:, 0]) * m_lat) > 0.01  # the difference is real
    # and the new one is better than the old against the exact ellipsoid: the height error is gone
    back = _independent_geodetic_to_enu(new, ORIGIN)
    assert np.max(np.abs(back - enu)) < 1e-6
    assert np.max(np.abs(_independent_geodetic_to_enu(old, ORIGIN) - enu)) > 0.05


def test_round_trip_far_from_the_origin_and_near_a_pole():
    rng = np.random.default_rng(5)
    enu = rng.uniform(-20_000, 20_000, size=(300, 3))
    for origin in (ORIGIN, geodesy.GeodeticOrigin(-88.5, 179.9, -30.0), geodesy.GeodeticOrigin(0.0, 0.0)):
        geo = geodesy.enu_to_geodetic(enu, origin)
        assert np.max(np.abs(geodesy.geodetic_to_enu(geo, origin) - enu)) < 1e-6
        assert np.max(np.abs(_independent_geodetic_to_enu(geo, origin) - enu)) < 1e-5


def test_shapes_and_empty_input():
    assert geodesy.enu_to_geodetic(np.zeros((0, 3)), ORIGIN).shape == (0, 3)
    one = geodesy.enu_to_geodetic(np.zeros(3), ORIGIN)
    assert one.shape == (1, 3) and one[0].tolist() == pytest.approx([51.5, -1.25, 80.0])


@pytest.mark.parametrize(
    "text, needle",
    [
        ("51.5", "LAT,LON"),
        ("a,b", "LAT,LON"),
        ("95,0", "lat_deg"),
        ("0,200", "lon_deg"),
        ("0,0,nan", "alt_m"),
        ("0,0,1e7", "alt_m"),
    ],
)
def test_bad_origin_is_one_line_naming_the_field(text, needle):
    with pytest.raises(InputError) as info:
        geodesy.parse_origin(text)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_a_repeated_conversion_is_the_same_and_a_changed_one_is_fresh():
    # enu_to_geodetic remembers its last conversions: a repeat returns an equal copy, any
    # changed point (a sign of zero included) or origin is converted anew
    import pymap3d  # type: ignore[import-untyped]

    origin = geodesy.GeodeticOrigin(47.3, 8.5, 400.0)
    points = np.array([[10.0, -20.0, 5.0], [0.0, 300.0, 40.0]])
    first = geodesy.enu_to_geodetic(points, origin)
    first[0, 0] = 0.0  # the caller's copy: the remembered result does not change
    again = geodesy.enu_to_geodetic(points.copy(), origin)
    fresh = pymap3d.enu2geodetic(points[:, 0], points[:, 1], points[:, 2], 47.3, 8.5, 400.0)
    np.testing.assert_array_equal(again, np.stack(fresh, axis=1))
    moved = points.copy()
    moved[1, 0] = -0.0
    np.testing.assert_array_equal(geodesy.enu_to_geodetic(moved, origin)[0], again[0])
    other = geodesy.enu_to_geodetic(points, geodesy.GeodeticOrigin(47.3, 8.6, 400.0))
    assert other[0, 1] != again[0, 1]
    nudged = points.copy()
    nudged[0, 0] += 1.0
    assert geodesy.enu_to_geodetic(nudged, origin)[0, 1] != again[0, 1]
