"""Tests for swarmtrack.formats: the edge files of shared/spec/formats.md."""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.builders import look_at_camera
from geometry.errors import InputError
from geometry.rig import Rig
from swarmtrack.formats import (
    TracksWriter,
    check_writable,
    read_detections,
    read_tracks,
    read_truth,
    write_detections,
    write_json_atomic,
    write_truth,
)
from tracker.types import FrameResult, TrackStatus

SPEC = Path(__file__).resolve().parents[2].parent / "shared" / "spec" / "formats.md"

# The headers as formats.md writes them (the contract, typed out independently).
SPEC_DETECTIONS = "frame,time,camera,cx,cy,w,h,score"
SPEC_TRUTH = "frame,time,drone_id,x,y,z,vx,vy,vz"
SPEC_TRACKS = "frame,time,track_id,x,y,z,vx,vy,vz,status"
SPEC_COVARIANCE = "var_x,var_y,var_z,cov_xy,cov_xz,cov_yz"

BASE_DETECTIONS = [
    SPEC_DETECTIONS,  # line 1
    "0,0.0,left,10,20,3,4,0.9",  # line 2
    "0,0.0,right,11,21,3,4,0.8",  # line 3
    "1,0.1,left,12,22,3,4,0.7",  # line 4
    "1,0.1,right,13,23,3,4,0.6",  # line 5
]


def make_rig(names: tuple[str, ...] = ("left", "right")) -> Rig:
    cams = [
        look_at_camera(name, (float(i), 0.0, 0.0), (float(i), 10.0, 0.0), focal_px=800.0, width=640, height=480)
        for i, name in enumerate(names)
    ]
    return Rig(tuple(cams))


def write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def random_detections(rng: np.random.Generator, names: tuple[str, ...], n: int, n_frames: int) -> dict:
    frame = np.sort(rng.integers(0, n_frames, n))
    return {
        "frame": frame,
        "time_s": frame / 30.0 + 0.0,
        "camera": rng.choice(np.array(names), n),
        "centers_px": rng.uniform(-50, 700, (n, 2)),
        "sizes_px": rng.uniform(0, 30, (n, 2)),
        "scores": rng.uniform(0, 1, n),
        "class_id": rng.integers(0, 3, n),
        "truth_id": rng.integers(-1, 50, n),
    }


def brute_force_sorted(frame: np.ndarray, camera_index: np.ndarray) -> list[int]:
    return sorted(range(len(frame)), key=lambda i: (frame[i], camera_index[i], i))


# ----------------------------------------------------------------------------- headers


def spec_headers() -> list[str]:
    if not SPEC.exists():
        pytest.skip(f"{SPEC} not present")
    return [line for line in SPEC.read_text().splitlines() if re.fullmatch(r"frame,[a-z_,]+", line)]


def test_spec_headers_match_module_constants() -> None:
    headers = spec_headers()
    assert SPEC_DETECTIONS in headers and SPEC_TRUTH in headers and SPEC_TRACKS in headers
    assert SPEC_COVARIANCE.replace(",", "") in SPEC.read_text().replace(",", "").replace("`", "")


def test_written_headers_start_with_the_spec(tmp_path: Path) -> None:
    rig = make_rig()
    det = random_detections(np.random.default_rng(0), rig.names, 5, 3)
    write_detections(tmp_path / "d.csv", det, rig)
    truth = {"frame": [0], "time_s": [0.0], "drone_id": [1], "position": [[1, 2, 3]], "velocity": [[0, 0, 0]]}
    write_truth(tmp_path / "t.csv", truth)
    assert (tmp_path / "d.csv").read_text().splitlines()[0] == SPEC_DETECTIONS + ",class,truth_id"
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == SPEC_TRUTH
    with TracksWriter(tmp_path / "a.csv") as writer:
        pass
    with TracksWriter(tmp_path / "b.csv", with_covariance=False) as writer:
        assert writer.rows_written == 0
    assert (tmp_path / "a.csv").read_text() == SPEC_TRACKS + "," + SPEC_COVARIANCE + "\n"
    assert (tmp_path / "b.csv").read_text() == SPEC_TRACKS + "\n"


# ----------------------------------------------------------------------------- detections


def test_detections_round_trip_sorted_by_frame_then_rig_camera(tmp_path: Path) -> None:
    rig = make_rig(("left", "right", "top"))
    rng = np.random.default_rng(1)
    det = random_detections(rng, rig.names, 400, 20)
    shuffle = rng.permutation(400)
    det = {k: np.asarray(v)[shuffle] for k, v in det.items()}
    write_detections(tmp_path / "d.csv", det, rig)
    got = read_detections(tmp_path / "d.csv", rig)
    index = np.array([rig.names.index(c) for c in det["camera"]])
    order = brute_force_sorted(det["frame"], index)
    np.testing.assert_array_equal(got.frame, det["frame"][order])
    np.testing.assert_array_equal(got.camera_index, index[order])
    np.testing.assert_array_equal(got.camera, det["camera"][order])
    np.testing.assert_allclose(got.time_s, det["time_s"][order], atol=5e-7)
    np.testing.assert_allclose(got.centers_px, det["centers_px"][order], atol=5e-5)
    np.testing.assert_allclose(got.sizes_px, det["sizes_px"][order], atol=5e-5)
    np.testing.assert_allclose(got.scores, det["scores"][order], atol=5e-7)
    np.testing.assert_array_equal(got.class_id, det["class_id"][order])
    np.testing.assert_array_equal(got.truth_id, det["truth_id"][order])
    # line numbers point back to the file rows (header = 1)
    lines = (tmp_path / "d.csv").read_text().splitlines()
    assert all(lines[ln - 1].split(",")[2] == cam for ln, cam in zip(got.line[:20], got.camera[:20]))


def test_write_detections_accepts_camera_index(tmp_path: Path) -> None:
    rig = make_rig()
    det = random_detections(np.random.default_rng(2), rig.names, 30, 5)
    by_index = {k: v for k, v in det.items() if k not in ("camera", "class_id", "truth_id")}
    by_index["camera_index"] = np.array([rig.names.index(c) for c in det["camera"]])
    write_detections(tmp_path / "a.csv", det, rig)
    write_detections(tmp_path / "b.csv", by_index, rig)
    a = [line.split(",")[:8] for line in (tmp_path / "a.csv").read_text().splitlines()]
    b = [line.split(",") for line in (tmp_path / "b.csv").read_text().splitlines()]
    assert a == b


def test_write_detections_rejects_bad_columns(tmp_path: Path) -> None:
    rig = make_rig()
    det = random_detections(np.random.default_rng(3), rig.names, 4, 2)
    with pytest.raises(InputError, match="'middle'.*'left', 'right'"):
        write_detections(tmp_path / "d.csv", {**det, "camera": np.array(["middle"] * 4)}, rig)
    with pytest.raises(ValueError, match="scores"):
        write_detections(tmp_path / "d.csv", {**det, "scores": np.array([0.1, np.nan, 0.2, 0.3])}, rig)
    with pytest.raises(ValueError, match=r"centers_px.*shape"):
        write_detections(tmp_path / "d.csv", {**det, "centers_px": np.zeros((4, 3))}, rig)
    assert not list(tmp_path.iterdir())


def brute_force_frames(path: Path, rig: Rig) -> list[tuple[int, float, dict[str, np.ndarray]]]:
    rows = [line.split(",") for line in path.read_text().splitlines()[1:]]
    used = {r[2] for r in rows}
    out = []
    for frame in sorted({int(r[0]) for r in rows}):
        mine = [r for r in rows if int(r[0]) == frame]
        views = {
            name: np.array([[float(r[3]), float(r[4])] for r in mine if r[2] == name]).reshape(-1, 2)
            for name in rig.names
            if name in used
        }
        out.append((frame, max(float(r[1]) for r in mine), views))
    return out


def test_frames_match_brute_force_grouping(tmp_path: Path) -> None:
    rig = make_rig(("left", "right", "top"))
    det = random_detections(np.random.default_rng(4), ("left", "right"), 300, 40)  # top never used
    det["time_s"] = det["time_s"] + np.where(det["camera"] == "right", 0.0004, 0.0)  # unsynchronised stamps
    write_detections(tmp_path / "d.csv", det, rig)
    got = list(read_detections(tmp_path / "d.csv", rig).frames(rig))
    want = brute_force_frames(tmp_path / "d.csv", rig)
    assert [f.frame for f in got] == [w[0] for w in want]
    for frame, (_, time_s, views) in zip(got, want):
        assert frame.time_s == pytest.approx(time_s, abs=1e-12)
        assert set(frame.views) == {"left", "right"}
        for name, centers in views.items():
            np.testing.assert_array_equal(frame.views[name].centers_px, centers)
            assert frame.views[name].sizes_px.shape == (len(centers), 2)
            assert frame.views[name].scores.shape == (len(centers),)


def test_frames_fill_gaps_interpolates_time(tmp_path: Path) -> None:
    lines = [SPEC_DETECTIONS, "0,0.0,left,1,1,0,0,1", "1,0.1,right,1,1,0,0,1", "4,0.4,left,1,1,0,0,1"]
    det = read_detections(write_lines(tmp_path / "d.csv", lines), make_rig())
    assert [f.frame for f in det.frames()] == [0, 1, 4]
    filled = list(det.frames(fill_gaps=True))
    assert [f.frame for f in filled] == [0, 1, 2, 3, 4]
    assert [f.time_s for f in filled] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert {name: len(v) for name, v in filled[2].views.items()} == {"left": 0, "right": 0}
    assert {name: len(v) for name, v in filled[1].views.items()} == {"left": 0, "right": 1}


def test_frames_rejects_another_rig(tmp_path: Path) -> None:
    det = read_detections(write_lines(tmp_path / "d.csv", BASE_DETECTIONS), make_rig())
    with pytest.raises(ValueError, match="differ"):
        next(det.frames(make_rig(("a", "b"))))


def test_header_only_file_is_valid(tmp_path: Path) -> None:
    det = read_detections(write_lines(tmp_path / "d.csv", [SPEC_DETECTIONS]), make_rig(), warn=lambda m: None)
    assert len(det) == 0 and det.centers_px.shape == (0, 2)
    assert list(det.frames(fill_gaps=True)) == []


def test_columns_found_by_name_extra_columns_ignored(tmp_path: Path) -> None:
    lines = ["note,score,h,w,cy,cx,camera,time,frame", "x,0.5,4,3,2,1,right,0.25,7", "y z,1,0,0,6,5,left,0.25,7"]
    det = read_detections(write_lines(tmp_path / "d.csv", lines), make_rig())
    np.testing.assert_array_equal(det.camera, ["left", "right"])
    np.testing.assert_array_equal(det.centers_px, [[5, 6], [1, 2]])
    np.testing.assert_array_equal(det.sizes_px, [[0, 0], [3, 4]])
    assert det.class_id is None and det.truth_id is None


def test_crlf_blank_lines_and_bom(tmp_path: Path) -> None:
    text = "\ufeff" + "\r\n".join(BASE_DETECTIONS[:3] + ["", "  "] + BASE_DETECTIONS[3:]) + "\r\n\r\n"
    (tmp_path / "d.csv").write_text(text, encoding="utf-8", newline="")
    det = read_detections(tmp_path / "d.csv", make_rig())
    assert len(det) == 4
    np.testing.assert_array_equal(det.line, [2, 3, 6, 7])


def test_camera_without_detections_warns(tmp_path: Path) -> None:
    messages: list[str] = []
    rig = make_rig(("left", "right", "top"))
    det = read_detections(write_lines(tmp_path / "detections.csv", BASE_DETECTIONS), rig, warn=messages.append)
    assert messages == ["detections.csv: camera 'top' has no detections"]
    assert all(set(f.views) == {"left", "right"} for f in det.frames())


def test_times_may_differ_across_cameras(tmp_path: Path) -> None:
    lines = list(BASE_DETECTIONS)
    lines[2] = "0,0.004,right,11,21,3,4,0.8"  # line 3
    det = read_detections(write_lines(tmp_path / "d.csv", lines), make_rig())
    assert next(det.frames()).time_s == pytest.approx(0.004)


def replace(line_no: int, text: str) -> list[str]:
    lines = list(BASE_DETECTIONS)
    lines[line_no - 1] = text
    return lines


DETECTION_ERRORS = [
    # (file lines, line, field, fragments of the message)
    (replace(4, "1,0.1,left,abc,22,3,4,0.7"), 4, "cx", ["'abc'"]),
    (replace(3, "0,0.0,right,11,nan,3,4,0.8"), 3, "cy", ["finite", "nan"]),
    (replace(5, "1,inf,right,13,23,3,4,0.6"), 5, "time", ["finite", "inf"]),
    (replace(4, "1,0.1,left,12,22,-3,4,0.7"), 4, "w", [">= 0", "-3.0"]),
    (replace(2, "0,0.0,left,10,20,3,-0.5,0.9"), 2, "h", [">= 0", "-0.5"]),
    (replace(5, "1,0.1,right,13,23,3,4,1.5"), 5, "score", ["[0, 1]", "1.5"]),
    (replace(3, "0,0.0,right,11,21,3,4,-0.1"), 3, "score", ["[0, 1]", "-0.1"]),
    (replace(4, "1.5,0.1,left,12,22,3,4,0.7"), 4, "frame", ["integer", "1.5"]),
    (replace(3, "0,0.0,middle,11,21,3,4,0.8"), 3, "camera", ["'middle'", "'left', 'right'"]),
    (replace(4, "1,-0.1,left,12,22,3,4,0.7"), 4, "time", ["backwards", "'left'", "line 2"]),
    (BASE_DETECTIONS + ["0,0.05,left,10,20,3,4,0.9"], 6, "time", ["frame 0", "line 2", "'left'"]),
    (replace(4, "1,0.1,left,12,22,3,4"), 4, None, ["expected 8", "got 7"]),
    (replace(4, "1,0.1,left,12,22,3,4,0.7,"), 4, None, ["expected 8", "got 9"]),
    (replace(5, '1,0.1,"right",13,"x",3,4,0.6'), 5, "cy", ["'x'"]),  # quotes: csv reader path
    (replace(5, "1.5,0.1,right,13,23,3,4,0.6")[:2] + ["0,0.0,right,11,21,3,4,7"] + replace(5, "1.5,0.1,right,13,23,3,4,0.6")[3:],
     3, "score", ["[0, 1]"]),  # the earliest bad line wins, whatever the field
    ([SPEC_DETECTIONS, "0,0.0,left,1,1,0,0,1", "0,0.5,right,1,1,0,0,1", "1,0.1,left,1,1,0,0,1"], 4, "time",
     ["frame 1", "earlier than frame 0"]),  # frame times (latest camera) must not decrease
]


@pytest.mark.parametrize(("lines", "line", "field", "fragments"), DETECTION_ERRORS)
def test_detection_errors_name_file_line_and_field(tmp_path: Path, lines: list[str], line: int, field: str | None, fragments: list[str]) -> None:
    path = write_lines(tmp_path / "dets.csv", lines)
    with pytest.raises(InputError) as info:
        read_detections(path, make_rig())
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}:{line}: ")
    if field is not None:
        assert f"field {field}:" in message
    for fragment in fragments:
        assert fragment in message


def test_file_level_errors(tmp_path: Path) -> None:
    rig = make_rig()
    with pytest.raises(InputError, match=r"nope\.csv: file not found"):
        read_detections(tmp_path / "nope.csv", rig)
    with pytest.raises(InputError, match="is a directory"):
        read_detections(tmp_path, rig)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match=r"empty\.csv: empty file.*frame,time,camera"):
        read_detections(tmp_path / "empty.csv", rig)
    (tmp_path / "blank.csv").write_text("\n  \n")
    with pytest.raises(InputError, match="empty file"):
        read_detections(tmp_path / "blank.csv", rig)
    (tmp_path / "bin.csv").write_bytes(b"frame,time\xff\xfe\n")
    with pytest.raises(InputError, match="UTF-8"):
        read_detections(tmp_path / "bin.csv", rig)


def test_missing_and_duplicate_header_columns(tmp_path: Path) -> None:
    path = write_lines(tmp_path / "d.csv", ["frame,time,camera,cx,cy,w,h", "0,0,left,1,1,1,1"])
    with pytest.raises(InputError) as info:
        read_detections(path, make_rig())
    assert str(info.value) == f"{path}:1: missing column score; the header must name {SPEC_DETECTIONS}"
    write_lines(path, [SPEC_DETECTIONS + ",cx", "0,0,left,1,1,1,1,1,2"])
    with pytest.raises(InputError, match=r":1: column 'cx' appears twice"):
        read_detections(path, make_rig())


def test_blank_lines_keep_line_numbers_in_errors(tmp_path: Path) -> None:
    lines = BASE_DETECTIONS[:3] + [""] + ["1,0.1,left,12,22,3,4,2"]
    with pytest.raises(InputError, match=r"d\.csv:5: field score"):
        read_detections(write_lines(tmp_path / "d.csv", lines), make_rig())


names_st = st.sampled_from(("left", "right", "top"))
row_st = st.tuples(
    st.integers(0, 6), names_st, st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(0, 500), st.floats(0, 500), st.floats(0, 1)
)


@settings(max_examples=30, deadline=None)
@given(rows=st.lists(row_st, max_size=25))
def test_round_trip_and_parsers_agree(tmp_path_factory: pytest.TempPathFactory, rows: list[tuple]) -> None:
    """Write → read returns the rows (sorted); numpy's reader and the csv-module reader agree."""
    folder = tmp_path_factory.mktemp("rt")
    rig = make_rig(("left", "right", "top"))
    n = len(rows)
    cols = {
        "frame": np.array([r[0] for r in rows], dtype=np.int64),
        "time_s": np.array([r[0] * 0.04 for r in rows]),
        "camera": np.array([r[1] for r in rows], dtype=str),
        "centers_px": np.array([r[2:4] for r in rows]).reshape(n, 2),
        "sizes_px": np.array([r[4:6] for r in rows]).reshape(n, 2),
        "scores": np.array([r[6] for r in rows]),
    }
    write_detections(folder / "d.csv", cols, rig)
    fast = read_detections(folder / "d.csv", rig)
    text = (folder / "d.csv").read_text()
    (folder / "q.csv").write_text(re.sub(r",(left|right|top),", r',"\1",', text))  # quotes force the csv path
    slow = read_detections(folder / "q.csv", rig)
    index = np.array([rig.names.index(c) for c in cols["camera"]], dtype=np.int64)
    order = brute_force_sorted(cols["frame"], index)
    for got in (fast, slow):
        np.testing.assert_array_equal(got.frame, cols["frame"][order])
        np.testing.assert_array_equal(got.camera_index, index[order])
        np.testing.assert_allclose(got.centers_px, cols["centers_px"][order], atol=5e-5)
        np.testing.assert_allclose(got.sizes_px, cols["sizes_px"][order], atol=5e-5)
        np.testing.assert_allclose(got.scores, cols["scores"][order], atol=5e-7)
    for name in ("time_s", "centers_px", "sizes_px", "scores", "line"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert sum(len(v) for f in fast.frames() for v in f.views.values()) == n


# ----------------------------------------------------------------------------- truth


def random_truth(rng: np.random.Generator, n_frames: int, n_drones: int, *, visible: bool) -> dict:
    frame = np.repeat(np.arange(n_frames), n_drones)
    out = {
        "frame": frame,
        "time_s": frame * 0.05,
        "drone_id": np.tile(rng.permutation(100)[:n_drones], n_frames),
        "position": rng.normal(0, 50, (frame.size, 3)),
        "velocity": rng.normal(0, 5, (frame.size, 3)),
    }
    if visible:
        out["visible_views"] = rng.integers(0, 3, frame.size)
    return out


@pytest.mark.parametrize("visible", [True, False])
def test_truth_round_trip(tmp_path: Path, visible: bool) -> None:
    truth = random_truth(np.random.default_rng(5), 6, 7, visible=visible)
    write_truth(tmp_path / "truth.csv", truth)
    header = (tmp_path / "truth.csv").read_text().splitlines()[0]
    assert header == SPEC_TRUTH + (",visible_views" if visible else "")
    got = read_truth(tmp_path / "truth.csv")
    order = sorted(range(len(truth["frame"])), key=lambda i: (truth["frame"][i], truth["drone_id"][i]))
    assert set(got) == set(truth)
    for name, value in truth.items():
        np.testing.assert_allclose(got[name], np.asarray(value)[order], atol=5e-7)
    assert got["frame"].dtype == np.int64 and got["drone_id"].dtype == np.int64


def test_truth_table_object_is_accepted(tmp_path: Path) -> None:
    from scenarios.tables import TruthTable

    truth = random_truth(np.random.default_rng(6), 3, 2, visible=True)
    order = np.lexsort((truth["drone_id"], truth["frame"]))
    table = TruthTable(**{k: np.asarray(v)[order] for k, v in truth.items()})
    write_truth(tmp_path / "t.csv", table)
    np.testing.assert_allclose(read_truth(tmp_path / "t.csv")["position"], table.position, atol=5e-7)


TRUTH_BASE = [SPEC_TRUTH, "0,0.0,1,0,0,0,0,0,0", "0,0.0,2,1,1,1,0,0,0", "1,0.1,1,0,0,0,0,0,0"]


@pytest.mark.parametrize(
    ("bad_line", "line", "field", "fragment"),
    [
        ("1,0.1,2,0,0,0,0,nan,0", 5, "vy", "finite"),
        ("1,0.1,2.5,0,0,0,0,0,0", 5, "drone_id", "integer"),
        ("1,0.1,1,0,0,0,0,0,0", 5, "drone_id", "drone_id 1 appears twice in frame 1 (lines 4 and 5)"),
        ("1,0.2,2,0,0,0,0,0,0", 5, "time", "frame 1 has time 0.2"),
        ("2,0.05,2,0,0,0,0,0,0", 5, "time", "backwards"),
        ("1,0.1,2,0,zero,0,0,0,0", 5, "y", "'zero'"),
    ],
)
def test_truth_errors(tmp_path: Path, bad_line: str, line: int, field: str, fragment: str) -> None:
    path = write_lines(tmp_path / "truth.csv", TRUTH_BASE + [bad_line])
    with pytest.raises(InputError) as info:
        read_truth(path)
    assert str(info.value).startswith(f"{path}:{line}: field {field}: ")
    assert fragment in str(info.value)


# ----------------------------------------------------------------------------- tracks


def frame_result(rng: np.random.Generator, frame: int, ids: list[int], status: list[int]) -> FrameResult:
    m = len(ids)
    A = rng.normal(size=(m, 6, 6))
    return FrameResult(
        frame=frame,
        time_s=frame / 30.0,
        track_ids=np.array(ids, dtype=np.int64),
        status=np.array(status, dtype=np.int8),
        states=rng.normal(0, 20, (m, 6)),
        covariances=A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(6),
        age_s=np.zeros(m),
        time_since_update_s=np.zeros(m),
        nis=np.full(m, np.nan),
        nis_dof=np.zeros(m, dtype=np.int64),
        camera_masks=np.zeros(m, dtype=np.int64),
    )


C, K, T = TrackStatus.CONFIRMED, TrackStatus.COASTING, TrackStatus.TENTATIVE


def test_tracks_writer_round_trip_only_reported_sorted(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    results = [
        frame_result(rng, 0, [5, 2, 9], [C, T, K]),
        frame_result(rng, 1, [], []),
        frame_result(rng, 3, [9, 5, 2, 11], [C, C, C, T]),
    ]
    with TracksWriter(tmp_path / "tracks.csv") as writer:
        for result in results:
            writer.write_frame(result)
    assert writer.closed and writer.rows_written == 5
    got = read_tracks(tmp_path / "tracks.csv")
    want = [(r, i) for r in results for i in sorted(range(len(r.track_ids)), key=lambda i: r.track_ids[i]) if r.status[i] != T]
    names = {C: "confirmed", K: "coasting"}
    assert got["frame"].tolist() == [r.frame for r, _ in want]
    assert got["track_id"].tolist() == [int(r.track_ids[i]) for r, i in want]
    assert got["status"].tolist() == [names[TrackStatus(r.status[i])] for r, i in want]
    np.testing.assert_allclose(got["time_s"], [r.time_s for r, _ in want], atol=5e-7)
    np.testing.assert_allclose(got["position"], [r.states[i, :3] for r, i in want], atol=5e-7)
    np.testing.assert_allclose(got["velocity"], [r.states[i, 3:] for r, i in want], atol=5e-7)
    np.testing.assert_allclose(got["covariance"], [r.covariances[i, :3, :3] for r, i in want], rtol=1e-8)


def test_tracks_writer_flushes_each_frame(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    path = tmp_path / "tracks.csv"
    with TracksWriter(path, with_covariance=False) as writer:
        writer.write_frame(frame_result(rng, 0, [1, 2], [C, C]))
        writer.write_frame(frame_result(rng, 1, [1, 2, 3], [C, K, T]))
        partial = read_tracks(path)  # while the writer is still open
        assert partial["frame"].tolist() == [0, 0, 1, 1]
        assert "covariance" not in partial
        writer.write_frame(frame_result(rng, 2, [1], [C]))
    assert read_tracks(path)["frame"].tolist() == [0, 0, 1, 1, 2]


def test_tracks_writer_bad_path_and_frame_order(tmp_path: Path) -> None:
    bad = tmp_path / "no" / "such" / "tracks.csv"
    with pytest.raises(InputError) as info:
        TracksWriter(bad)
    assert str(info.value).startswith(f"{bad}: cannot open for writing: ")
    assert "No such file" in str(info.value)
    rng = np.random.default_rng(9)
    with TracksWriter(tmp_path / "t.csv") as writer:
        writer.write_frame(frame_result(rng, 4, [1], [C]))
        with pytest.raises(ValueError, match="frames must increase"):
            writer.write_frame(frame_result(rng, 4, [1], [C]))


TRACKS_BASE = [SPEC_TRACKS + "," + SPEC_COVARIANCE, "0,0.0,1,0,0,0,0,0,0,confirmed,1,1,1,0,0,0"]


@pytest.mark.parametrize(
    ("lines", "line", "field", "fragment"),
    [
        (TRACKS_BASE + ["1,0.1,1,0,0,0,0,0,0,lost,1,1,1,0,0,0"], 3, "status", "confirmed, coasting, got 'lost'"),
        (TRACKS_BASE + ["1,0.1,1,0,0,0,0,0,0,coasting,-1,1,1,0,0,0"], 3, "var_x", ">= 0"),
        (TRACKS_BASE + ["0,0.0,1,0,0,0,0,0,0,coasting,1,1,1,0,0,0"], 3, "track_id", "appears twice"),
        (TRACKS_BASE + ["1,0.1,1,0,0,0,0,0,0,coasting,1,1,1,0,0,nan"], 3, "cov_yz", "finite"),
        ([SPEC_TRACKS + ",var_x,var_y", "0,0.0,1,0,0,0,0,0,0,confirmed,1,1"], 1, None, "var_z, cov_xy, cov_xz, cov_yz missing"),
        ([SPEC_TRACKS.replace(",status", ""), "0,0.0,1,0,0,0,0,0,0"], 1, None, "missing column status"),
    ],
)
def test_tracks_errors(tmp_path: Path, lines: list[str], line: int, field: str | None, fragment: str) -> None:
    path = write_lines(tmp_path / "tracks.csv", lines)
    with pytest.raises(InputError) as info:
        read_tracks(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: " + (f"field {field}: " if field else ""))
    assert fragment in message


# ----------------------------------------------------------------------------- helpers


def test_check_writable(tmp_path: Path) -> None:
    check_writable(tmp_path / "out.csv")
    with pytest.raises(InputError, match="does not exist"):
        check_writable(tmp_path / "missing" / "out.csv")
    with pytest.raises(InputError, match="is a directory"):
        check_writable(tmp_path)
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="not a directory"):
        check_writable(tmp_path / "file" / "out.csv")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root can write anywhere")
def test_check_writable_read_only_directory(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(InputError, match="not writable"):
            check_writable(folder / "out.csv")
    finally:
        folder.chmod(0o755)


def test_write_json_atomic(tmp_path: Path) -> None:
    path = tmp_path / "report.json"
    write_json_atomic(path, {"mota": np.float64(0.5), "n": np.int64(3), "rmse": float("nan"), "v": np.arange(3), 1: (1, np.inf)})
    assert json.loads(path.read_text()) == {"mota": 0.5, "n": 3, "rmse": None, "v": [0, 1, 2], "1": [1, None]}
    with pytest.raises(TypeError):
        write_json_atomic(path, {"bad": object()})
    assert json.loads(path.read_text())["n"] == 3  # the old file survives a failed write
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_atomic_writes_replace_and_leave_no_temp_files(tmp_path: Path) -> None:
    path = tmp_path / "truth.csv"
    path.write_text("old")
    write_truth(path, random_truth(np.random.default_rng(10), 2, 2, visible=False))
    assert path.read_text().startswith(SPEC_TRUTH)
    assert [p.name for p in tmp_path.iterdir()] == ["truth.csv"]
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


# ----------------------------------------------------------------------------- speed


def test_speed_600k_detections_and_300k_track_rows(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """1000 drones x 300 frames x 2 cameras; prints timings, asserts only a loose bound."""
    rig = make_rig()
    rng = np.random.default_rng(11)
    n_drones, n_frames = 1000, 300
    frame = np.repeat(np.arange(n_frames), 2 * n_drones)
    det = {
        "frame": frame,
        "time_s": frame / 30.0,
        "camera_index": np.tile(np.repeat([0, 1], n_drones), n_frames),
        "centers_px": rng.uniform(0, 640, (frame.size, 2)),
        "sizes_px": rng.uniform(0, 20, (frame.size, 2)),
        "scores": rng.uniform(0, 1, frame.size),
    }
    t0 = time.perf_counter()
    write_detections(tmp_path / "d.csv", det, rig)
    t1 = time.perf_counter()
    parsed = read_detections(tmp_path / "d.csv", rig)
    t2 = time.perf_counter()
    n_rows = sum(len(v) for f in parsed.frames() for v in f.views.values())
    t3 = time.perf_counter()
    results = [frame_result(rng, f, list(range(n_drones)), [C] * n_drones) for f in range(n_frames)]
    t4 = time.perf_counter()
    with TracksWriter(tmp_path / "tracks.csv") as writer:
        for result in results:
            writer.write_frame(result)
    t5 = time.perf_counter()
    assert n_rows == frame.size and writer.rows_written == n_drones * n_frames
    with capsys.disabled():
        print(
            f"\n[formats speed] write detections {t1 - t0:.2f} s, read+validate {t2 - t1:.2f} s, "
            f"frames() {t3 - t2:.3f} s ({frame.size} rows); TracksWriter {t5 - t4:.2f} s ({writer.rows_written} rows)"
        )
    assert t2 - t1 < 10 and t5 - t4 < 10  # loose: shared CI machines vary widely
