"""Outputs never destroy anything (issue 16, rows 1-3): an output that is an input or another
output is refused before any work (one line, exit 2, the files untouched); SIGTERM and SIGHUP
stop a run like Ctrl-C, with every finished frame in every output."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmtrack.cli import main
from swarmtrack.io import read_tracks


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("flight")
    assert main(["simulate", "crossing", "--seed", "2", "--duration", "2", "--out", str(out)]) == 0
    return out


class _Run:
    def __init__(self, returncode: int, stderr: str) -> None:
        self.returncode, self.stderr = returncode, stderr


@pytest.fixture
def cli(capsys, monkeypatch):
    """``swarmtrack ARGS`` in this process (in folder ``cwd``): its exit code and stderr."""

    def run(*args: str, cwd: Path | None = None) -> _Run:
        if cwd is not None:
            monkeypatch.chdir(cwd)
        capsys.readouterr()
        code = main(list(args))
        return _Run(code, capsys.readouterr().err)

    return run


def _one_error_line(r, *words: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarmtrack: error: "), r.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def test_out_over_the_detections_is_refused_and_the_input_kept(flight: Path, tmp_path: Path, cli) -> None:
    det = tmp_path / "d.csv"
    det.write_bytes((flight / "detections.csv").read_bytes())
    before = det.read_bytes()
    r = cli("track", "--rig", str(flight / "rig.json"), "--detections", "d.csv", "--out", "d.csv", cwd=tmp_path)
    _one_error_line(r, "--out d.csv", "--detections d.csv")
    assert det.read_bytes() == before


def test_the_same_file_by_another_name_is_refused(flight: Path, tmp_path: Path, cli) -> None:
    det = tmp_path / "d.csv"
    det.write_bytes((flight / "detections.csv").read_bytes())
    os.link(det, tmp_path / "hard.csv")  # another name, same inode
    (tmp_path / "sub").mkdir()
    before = det.read_bytes()
    for out in ("hard.csv", "sub/../d.csv", str(det)):
        r = cli("track", "--rig", str(flight / "rig.json"), "--detections", "d.csv", "--out", out, cwd=tmp_path)
        _one_error_line(r, "--detections")
    os.symlink(det, tmp_path / "link.csv")
    r = cli("track", "--rig", str(flight / "rig.json"), "--detections", "link.csv", "--out", "d.csv", cwd=tmp_path)
    _one_error_line(r, "--out d.csv")
    assert det.read_bytes() == before


@pytest.mark.parametrize(
    "extra",
    [
        ("--stream", "jsonl:x.csv"),
        ("--rrd", "x.csv"),
        ("--stream", "sapient:x.csv", "--origin", "51,0"),
        ("--stream", "asterix:x.csv", "--origin", "51,0"),
    ],
    ids=["jsonl", "rrd", "sapient", "asterix"],
)
def test_two_outputs_on_one_file_are_refused(flight: Path, tmp_path: Path, extra: tuple[str, ...], cli) -> None:
    r = cli(
        "track", "--rig", str(flight / "rig.json"), "--detections", str(flight / "detections.csv"),
        "--out", "x.csv", *extra, cwd=tmp_path,
    )  # fmt: skip
    _one_error_line(r, "x.csv", "each output needs a file of its own")
    assert not (tmp_path / "x.csv").exists()  # refused before anything was written


def test_other_commands_check_their_outputs_too(flight: Path, tmp_path: Path, cli) -> None:
    tracks = tmp_path / "tracks.csv"
    assert main(["track", "--rig", str(flight / "rig.json"), "--detections", str(flight / "detections.csv"),
                 "--out", str(tracks), "--progress", "off"]) == 0  # fmt: skip
    kept = tracks.read_bytes()
    r = cli("eval", "--truth", str(flight / "truth.csv"), "--tracks", str(tracks), "--json", str(tracks))
    _one_error_line(r, "--json", "--tracks")
    r = cli("view", "--rig", str(flight / "rig.json"), "--tracks", str(tracks), "--rrd", str(tracks))
    _one_error_line(r, "--rrd", "--tracks")
    r = cli("report", "--tracks", str(tmp_path / "report.json"), "--rig", str(flight / "rig.json"),
             "--out", str(tmp_path))  # fmt: skip
    _one_error_line(r, "report.json")
    assert tracks.read_bytes() == kept


def test_dev_null_takes_several_outputs(flight: Path, cli) -> None:
    r = cli("track", "--rig", str(flight / "rig.json"), "--detections", str(flight / "detections.csv"),
            "--out", os.devnull, "--stream", f"jsonl:{os.devnull}", "--progress", "off")  # fmt: skip
    assert r.returncode == 0, r.stderr


# ---- stop signals


@pytest.fixture(scope="module")
def long_flight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("long")
    assert main(["simulate", "swarm-50", "--seed", "3", "--duration", "12", "--out", str(out)]) == 0
    return out


def _rrd_track_frames(path: Path) -> list[int]:
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.recordings()[0]
    reader.store(store=store).schema()  # raises for a file without its footer (not finalised)
    frames: set[int] = set()
    for chunk in reader.stream(store=store).filter(content="/world/tracks", components="Points3D:positions"):
        frames.update(f for f in chunk.to_record_batch().to_pydict().get("frame", []) if f is not None)
    return sorted(frames)


@pytest.mark.parametrize(
    "signum", [signal.SIGTERM, pytest.param(signal.SIGHUP, marks=pytest.mark.slow)], ids=["SIGTERM", "SIGHUP"]
)
def test_a_stop_signal_keeps_every_finished_frame_in_every_output(
    long_flight: Path, tmp_path: Path, signum: int
) -> None:
    out, rrd, jsonl = tmp_path / "tracks.csv", tmp_path / "run.rrd", tmp_path / "stream.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmtrack.cli", "track", "--rig", str(long_flight / "rig.json"),
         "--detections", str(long_flight / "detections.csv"), "--out", str(out), "--rrd", str(rrd),
         "--stream", f"jsonl:{jsonl}", "--progress", "off"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # the signal at its default disposition, whatever this run inherited: under nohup SIGHUP
        # arrives ignored, and the product keeps an inherited ignore (swarmtrack.pipeline.interrupt)
        preexec_fn=lambda: signal.signal(signum, signal.SIG_DFL),
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not out.exists() or out.stat().st_size < 150_000):
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before the signal; make the flight longer"
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, stderr
    assert stderr.strip().splitlines() == [
        f"swarmtrack: stopped by {name}; outputs hold every frame finished so far"
    ], stderr
    lines = out.read_text().splitlines()
    width = len(lines[0].split(","))
    assert all(len(line.split(",")) == width for line in lines) and out.read_text().endswith("\n")
    tracks = read_tracks(out)  # whole rows: the file parses
    messages = [json.loads(line) for line in jsonl.read_text().splitlines()]
    last = messages[-1]
    n_frames = int(np.unique(np.asarray([m["frame"] for m in messages])).size)
    assert n_frames == len(messages) and n_frames > 20
    # the stream's last frame is the last frame in tracks.csv, with the same tracks
    assert int(tracks["frame"].max()) == last["frame"]
    assert sorted(tracks["track_id"][tracks["frame"] == last["frame"]].tolist()) == sorted(
        t["id"] for t in last["tracks"]
    )
    # the recording was finalised (its footer written) and holds those frames too
    rrd_frames = _rrd_track_frames(rrd)
    assert rrd_frames[-1] == last["frame"]
    assert set(np.unique(tracks["frame"]).tolist()) <= set(rrd_frames)
