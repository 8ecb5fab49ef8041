"""``swarmtrack track --smooth`` keeps every column the causal file has (issue 16): with
``--origin`` (or a rig that carries one) the smoothed tracks.csv has ``lat_deg, lon_deg,
alt_m`` too, of the smoothed positions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swarmtrack.cli import main
from swarmtrack.geodesy import GeodeticOrigin, enu_to_geodetic

ORIGIN = GeodeticOrigin(51.5, -1.25, 80.0)


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("flight")
    assert main(["simulate", "swarm-50", "--seed", "1", "--duration", "3", "--drones", "12", "--out", str(out)]) == 0
    return out


def _track(flight: Path, out: Path, *extra: str, rig: Path | None = None) -> tuple[list[str], np.ndarray]:
    """Run ``track``; its tracks.csv's header and (frame, track_id, x, y, z) rows."""
    args = ["track", "--rig", str(rig or flight / "rig.json"), "--detections", str(flight / "detections.csv"),
            "--out", str(out), "--progress", "off", *extra]  # fmt: skip
    assert main(args) == 0
    lines = out.read_text().splitlines()
    return lines[0].split(","), np.loadtxt(out, delimiter=",", skiprows=1, usecols=(0, 2, 3, 4, 5), ndmin=2)


def _geodetic(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """(positions (M, 3) m, lat/lon/alt (M, 3)) of a tracks.csv with the geodetic columns."""
    header = out.read_text().splitlines()[0].split(",")
    cols = [header.index(n) for n in ("x", "y", "z", "lat_deg", "lon_deg", "alt_m")]
    rows = np.loadtxt(out, delimiter=",", skiprows=1, usecols=cols, ndmin=2)
    return rows[:, :3], rows[:, 3:]


def test_smoothed_file_keeps_the_geodetic_columns_of_its_own_positions(flight, tmp_path, capsys) -> None:
    causal_header, causal = _track(flight, tmp_path / "causal.csv", "--origin", "51.5,-1.25,80")
    header, smooth = _track(flight, tmp_path / "smooth.csv", "--origin", "51.5,-1.25,80", "--smooth")
    assert "smoothed" in capsys.readouterr().out
    assert header == causal_header and header[-3:] == ["lat_deg", "lon_deg", "alt_m"]
    # the same rows (frame, track) as the causal file, at other (smoothed) positions
    order = np.lexsort((causal[:, 1], causal[:, 0]))
    np.testing.assert_array_equal(smooth[:, :2], causal[order, :2])
    assert np.abs(smooth[:, 2:] - causal[order, 2:]).max() > 1e-3
    position, geo = _geodetic(tmp_path / "smooth.csv")
    np.testing.assert_allclose(geo, enu_to_geodetic(position, ORIGIN), atol=2e-6)


def test_the_rigs_origin_gives_the_columns_too(flight, tmp_path) -> None:
    rig = json.loads((flight / "rig.json").read_text())
    rig["origin"] = {"lat_deg": ORIGIN.lat_deg, "lon_deg": ORIGIN.lon_deg, "alt_m": ORIGIN.alt_m}
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(rig))
    header, _ = _track(flight, tmp_path / "smooth.csv", "--smooth", "--no-covariance", rig=path)
    assert header[-3:] == ["lat_deg", "lon_deg", "alt_m"] and "var_x" not in header
    position, geo = _geodetic(tmp_path / "smooth.csv")
    np.testing.assert_allclose(geo, enu_to_geodetic(position, ORIGIN), atol=2e-6)


def test_without_an_origin_there_are_no_geodetic_columns(flight, tmp_path) -> None:
    header, _ = _track(flight, tmp_path / "smooth.csv", "--smooth")
    assert "lat_deg" not in header
