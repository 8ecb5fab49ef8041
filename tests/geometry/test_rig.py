"""Tests for geometry.rig: the Rig container and rig.json in and out."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from geometry_helpers import MODERATE_DIST, make_camera

from geometry.errors import InputError
from geometry.rig import Rig, load_rig, rig_from_dict, rig_to_dict, save_rig

# The example of shared/spec/formats.md, plus a second camera.
SPEC_EXAMPLE = {
    "cameras": [
        {
            "name": "left",
            "width": 1920,
            "height": 1080,
            "K": [[960.0, 0.0, 960.0], [0.0, 960.0, 540.0], [0.0, 0.0, 1.0]],
            "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
            "R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
            "t": [0.0, 0.0, 0.0],
            "fps": 30.0,
        },
        {
            "name": "right",
            "width": 1920,
            "height": 1080,
            "K": [[960.0, 0.0, 960.0], [0.0, 960.0, 540.0], [0.0, 0.0, 1.0]],
            "R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
            "t": [-0.5, 0.0, 0.0],
        },
    ]
}


def _write(tmp_path: Path, data: object) -> Path:
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return p


def test_load_spec_example(tmp_path: Path) -> None:
    rig = load_rig(_write(tmp_path, SPEC_EXAMPLE))
    assert rig.names == ("left", "right") and len(rig) == 2
    left, right = rig.camera("left"), rig.camera("right")
    assert left.fps == 30.0 and right.fps is None
    assert right.dist.size == 0 and not left.has_distortion
    np.testing.assert_allclose(right.center_world, [0.5, 0.0, 0.0])
    assert rig.index("right") == 1 and [c.name for c in rig] == ["left", "right"]
    assert rig[0] is left


def test_extra_keys_are_ignored(tmp_path: Path) -> None:
    data = copy.deepcopy(SPEC_EXAMPLE)
    data["comment"] = "hello"
    data["cameras"][0]["serial"] = "XYZ"
    assert load_rig(_write(tmp_path, data)).names == ("left", "right")


def test_save_then_load_round_trips_exactly(tmp_path: Path) -> None:
    rig = Rig((make_camera(MODERATE_DIST, name="a", skew=0.3), make_camera(name="b")))
    path = tmp_path / "sub" / "out.json"
    path.parent.mkdir()
    save_rig(rig, path)
    assert load_rig(path) == rig
    assert rig_from_dict(rig_to_dict(rig)) == rig
    assert [p.name for p in path.parent.iterdir()] == ["out.json"]  # no temp file left


def test_time_offset_is_read_and_round_trips(tmp_path: Path) -> None:
    data = copy.deepcopy(SPEC_EXAMPLE)
    data["cameras"][1]["time_offset_s"] = -0.0125
    rig = load_rig(_write(tmp_path, data))
    assert rig.camera("right").time_offset_s == -0.0125
    assert rig.camera("left").time_offset_s == 0.0  # absent: on the common clock
    saved = rig_to_dict(rig)
    assert "time_offset_s" not in saved["cameras"][0]
    assert saved["cameras"][1]["time_offset_s"] == -0.0125
    assert rig_from_dict(saved) == rig
    save_rig(rig, tmp_path / "out.json")
    assert load_rig(tmp_path / "out.json") == rig
    assert load_rig(tmp_path / "out.json") != load_rig(_write(tmp_path, SPEC_EXAMPLE))  # the offset matters


def test_rig_without_offsets_is_written_as_before(tmp_path: Path) -> None:
    rig = load_rig(_write(tmp_path, SPEC_EXAMPLE))
    # the keys and values of the rig file as it was before time_offset_s existed
    keys = ["name", "width", "height", "K", "dist", "R", "t"]
    want = {
        "cameras": [
            {k: SPEC_EXAMPLE["cameras"][0].get(k) for k in keys + ["fps"]},
            {**{k: SPEC_EXAMPLE["cameras"][1].get(k) for k in keys}, "dist": []},
        ]
    }
    assert rig_to_dict(rig) == want
    save_rig(rig, tmp_path / "a.json")
    first = (tmp_path / "a.json").read_bytes()
    assert b"time_offset_s" not in first
    save_rig(load_rig(tmp_path / "a.json"), tmp_path / "b.json")
    assert (tmp_path / "b.json").read_bytes() == first
    data = copy.deepcopy(SPEC_EXAMPLE)
    data["cameras"][0]["time_offset_s"] = 0  # an explicit zero is the same rig and is not written back
    assert rig_to_dict(load_rig(_write(tmp_path, data))) == want


def test_save_replaces_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "rig.json"
    path.write_text("old")
    rig = Rig((make_camera(name="only"),))
    save_rig(rig, path)
    assert load_rig(path).names == ("only",)


def test_unknown_camera_name() -> None:
    rig = Rig((make_camera(name="a"),))
    with pytest.raises(InputError, match="unknown camera 'z'"):
        rig.camera("z")


def test_rig_rejects_duplicates_and_empty() -> None:
    with pytest.raises(InputError, match="duplicate"):
        Rig((make_camera(name="a"), make_camera(name="a")))
    with pytest.raises(InputError, match="at least one"):
        Rig(())


def _bad(mutate) -> dict:  # type: ignore[no-untyped-def]
    data = copy.deepcopy(SPEC_EXAMPLE)
    mutate(data)
    return data


def _set(cam: int, key: str, value: object):  # type: ignore[no-untyped-def]
    return lambda d: d["cameras"][cam].__setitem__(key, value)


def _delete(cam: int, key: str):  # type: ignore[no-untyped-def]
    return lambda d: d["cameras"][cam].pop(key)


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (_set(1, "K", [[0, 0, 0], [0, 0, 0], [0, 0, 1]]), r"cameras\[1\] \(right\): K: singular matrix"),
        (
            _set(1, "K", [[960, 0, 960], [0, 960, 540]]),
            r"cameras\[1\] \(right\): K: must have shape \(3, 3\), got \(2, 3\)",
        ),
        (_set(0, "K", [[960, 0, 960], [0, 960], [0, 0, 1]]), r"cameras\[0\] \(left\): K: expected a 3x3 array"),
        (_set(0, "K", "identity"), r"cameras\[0\] \(left\): K: expected a 3x3 array of numbers, got .identity."),
        (_set(0, "R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), r"cameras\[0\] \(left\): R: not a rotation"),
        (_set(0, "R", [[2, 0, 0], [0, 1, 0], [0, 0, 1]]), r"cameras\[0\] \(left\): R: not orthonormal"),
        (_set(1, "t", [0, 0]), r"cameras\[1\] \(right\): t: must have shape \(3,\)"),
        (_set(1, "t", [0, float("nan"), 0]), r"cameras\[1\] \(right\): t: must be finite"),
        (_set(0, "dist", [0.1, 0.2]), r"cameras\[0\] \(left\): dist: length"),
        (_set(0, "dist", [[0.1, 0.2]]), r"cameras\[0\] \(left\): dist: must be a flat list"),
        (_set(0, "width", 0), r"cameras\[0\] \(left\): width: must be a positive integer"),
        (_set(0, "height", "1080"), r"cameras\[0\] \(left\): height: must be a positive integer"),
        (_set(0, "fps", -30), r"cameras\[0\] \(left\): fps"),
        (_set(0, "fps", "30"), r"cameras\[0\] \(left\): fps"),
        (
            _set(1, "time_offset_s", "0.5"),
            r"cameras\[1\] \(right\): time_offset_s: must be a finite number of seconds, got '0.5'",
        ),
        (
            _set(1, "time_offset_s", True),
            r"cameras\[1\] \(right\): time_offset_s: must be a finite number of seconds, got True",
        ),
        (
            _set(0, "time_offset_s", None),
            r"cameras\[0\] \(left\): time_offset_s: must be a finite number of seconds, got None",
        ),
        (
            _set(0, "time_offset_s", float("nan")),
            r"cameras\[0\] \(left\): time_offset_s: must be a finite number of seconds, got nan",
        ),
        (_set(0, "time_offset_s", [0.1]), r"cameras\[0\] \(left\): time_offset_s: must be a finite number"),
        (_delete(1, "R"), r"cameras\[1\] \(right\): R: missing required field"),
        (_delete(0, "width"), r"cameras\[0\] \(left\): width: missing required field"),
        (_delete(1, "name"), r"cameras\[1\]: name: missing required field"),
        (_set(1, "name", "left"), r"cameras\[1\] \(left\): name: duplicate camera name \(also cameras\[0\]\)"),
        (lambda d: d["cameras"].__setitem__(0, [1, 2]), r"cameras\[0\]: expected a JSON object"),
        (lambda d: d.__setitem__("cameras", []), r"cameras: no cameras"),
        (lambda d: d.pop("cameras"), r"cameras: missing required field"),
        (lambda d: d.__setitem__("cameras", {"a": 1}), r"cameras: expected a list"),
    ],
)
def test_each_bad_field_is_one_line_naming_file_camera_and_field(tmp_path: Path, mutate, expected: str) -> None:  # type: ignore[no-untyped-def]
    path = _write(tmp_path, _bad(mutate))
    with pytest.raises(InputError, match=expected) as info:
        load_rig(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg


def test_top_level_must_be_an_object(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="rig.json: expected a JSON object"):
        load_rig(_write(tmp_path, [1, 2]))


def test_invalid_json_reports_line_and_column(tmp_path: Path) -> None:
    path = _write(tmp_path, '{\n  "cameras": [\n    {"name": "a",,}\n  ]\n}\n')
    with pytest.raises(InputError, match=r"rig.json:3:18: invalid JSON"):
        load_rig(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nope.json: rig file not found"):
        load_rig(tmp_path / "nope.json")


def test_unreadable_file(tmp_path: Path) -> None:
    # A directory cannot be read as a file on any platform we run on.
    with pytest.raises(InputError, match="cannot read rig file"):
        load_rig(tmp_path)


def test_non_utf8_file(tmp_path: Path) -> None:
    path = tmp_path / "rig.json"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match="cannot read rig file"):
        load_rig(path)


def test_rig_from_dict_uses_source_in_messages() -> None:
    with pytest.raises(InputError, match=r"^cli: cameras\[0\] \(left\): t"):
        rig_from_dict(_bad(_delete(0, "t")), source="cli")
