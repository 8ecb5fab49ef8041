"""The ``swarmtrack`` argument parser: every command, its options and their help."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from swarmtrack import __version__
from swarmtrack.cli.options_batch import add_batch_commands
from swarmtrack.cli.options_cuas import add_cuas_options
from swarmtrack.cli.options_eval import add_eval_options
from swarmtrack.cli.options_interop import add_interop_commands
from swarmtrack.cli.options_outputs import add_output_options

#: the tracker's pixel noise for boxes from the detectors, px: the shipped model's box centres
#: scatter ~1-1.2 px rms about the true drone centre on rendered swarm-50, with heavier tails
#: (benchmarks/bench_detect.py); 1.5 px keeps the covariance honest (NEES ~3.7, ideal 3)
DETECTOR_PIXEL_SIGMA = 1.5


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarmtrack",
        description="Detect, localise and track drone swarms in 3D from calibrated multi-camera detections.",
    )
    parser.add_argument("--version", action="version", version=f"swarmtrack {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")

    p = sub.add_parser(
        "simulate",
        help="write a synthetic flight: rig.json, truth.csv, detections.csv",
        description="Simulate a named scenario and write rig.json, truth.csv and detections.csv.",
    )
    p.add_argument("scenario", help="scenario name (see --list)", nargs="?")
    p.add_argument("--list", action="store_true", help="list the built-in scenarios and exit")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--out", type=Path, help="output folder (created)")
    _add_scenario_options(p)
    _add_render_options(p)
    p.set_defaults(command="simulate")

    p = sub.add_parser(
        "track",
        help="track detections.csv into tracks.csv",
        description="Track the detections of a calibrated rig into 3D tracks (tracks.csv).",
    )
    p.add_argument("--rig", type=Path, required=True, help="rig.json")
    p.add_argument("--detections", type=Path, help="detections.csv (or give --video / --images)")
    p.add_argument("--out", type=Path, required=True, help="tracks.csv to write (progressively)")
    p.add_argument("--no-covariance", action="store_true", help="omit the position covariance columns")
    p.add_argument(
        "--smooth",
        action="store_true",
        help="offline: Rauch-Tung-Striebel smoothing of every track; tracks.csv is replaced at the end. "
        "The forward filter is the one the other options give (unchanged); the smoother uses its "
        "model, each track's adaptive process-noise level included",
    )
    _add_video_options(p)
    _add_tracker_options(p)
    _add_rerun_options(p)
    add_output_options(p)
    _add_stream_options(p)
    add_cuas_options(p)
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress line on stderr")
    p.set_defaults(command="track")

    p = sub.add_parser(
        "detect",
        help="run a 2D detector on videos or image folders into detections.csv",
        description="Detect drones in every view of every frame (detect once, track many times).",
    )
    p.add_argument("--rig", type=Path, required=True, help="rig.json")
    p.add_argument("--out", type=Path, required=True, help="detections.csv to write")
    _add_video_options(p)
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto")
    p.set_defaults(command="detect")

    p = sub.add_parser(
        "report",
        help="per-track report, plots and a one-page HTML summary of a flight",
        description="Write report/: per-track table (CSV, JSON), swarm summary, plots and index.html.",
    )
    p.add_argument("--tracks", type=Path, required=True)
    p.add_argument("--rig", type=Path, required=True)
    p.add_argument("--truth", type=Path, help="truth.csv: adds the evaluation and error-vs-range")
    p.add_argument("--assets", type=Path, help="assets.json: min range to each protected asset")
    p.add_argument("--out", type=Path, required=True, help="report folder (created)")
    p.add_argument("--pixel-sigma", type=float, default=1.0, help="detection noise for the Cramér-Rao curve, px")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(command="report")

    p = sub.add_parser(
        "eval",
        help="score tracks.csv against truth.csv",
        description="CLEAR-MOT (MOTA, MOTP), IDF1, ID switches, fragmentations, RMSE, NEES and "
        "range error per range bin, in 3D.",
    )
    p.add_argument("--truth", type=Path, required=True, help="truth.csv")
    p.add_argument("--tracks", type=Path, required=True, help="tracks.csv")
    p.add_argument(
        "--rig", type=Path, help="rig.json: ranges are measured from the mean camera centre (else the origin)"
    )
    p.add_argument("--json", type=Path, help="also write every figure as JSON here")
    add_eval_options(p)
    p.set_defaults(command="eval")

    p = sub.add_parser(
        "view",
        help="build a Rerun recording from the files of an earlier run",
        description="Write a Rerun recording (.rrd) from rig.json, tracks.csv and optionally "
        "detections.csv and truth.csv, without re-tracking.",
    )
    p.add_argument("--rig", type=Path, required=True)
    p.add_argument("--tracks", type=Path, required=True)
    p.add_argument("--detections", type=Path)
    p.add_argument("--truth", type=Path)
    p.add_argument("--rrd", type=Path, required=True, help="recording to write")
    p.set_defaults(command="view")

    p = sub.add_parser(
        "demo",
        help="simulate, track and evaluate a built-in scenario; print a summary",
        description="Simulate a built-in scenario, track it, evaluate against the truth and "
        "write a Rerun recording; prints a summary.",
    )
    p.add_argument("scenario", nargs="?", default="swarm-50", help="scenario (default swarm-50)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument(
        "--out", type=Path, default=Path("swarmtrack-demo"), help="output folder (default ./swarmtrack-demo)"
    )
    p.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    p.add_argument(
        "--from-detections",
        action="store_true",
        help="track the simulated detections instead of rendering images and running the detector "
        "(faster; default duration then 20 s)",
    )
    _add_scenario_options(p)
    _add_render_options(p, demo=True)
    g = p.add_argument_group("detector")
    g.add_argument("--detector", choices=("onnx", "blob"), default="onnx", help="onnx (the shipped model) or blob")
    g.add_argument("--model", type=Path, help="ONNX model (default: models/drone_detector.onnx)")
    g.add_argument("--conf", type=float, default=0.25, help="score threshold (default 0.25)")
    g.add_argument("--nms", type=float, default=0.45, help="NMS IoU threshold (default 0.45)")
    _add_resolution_options(g)
    g.add_argument("--threads", type=int, help="inference threads")
    _add_tracker_options(p)
    _add_eval_options(p)
    p.set_defaults(command="demo")
    add_batch_commands(sub)
    add_interop_commands(sub)
    return parser


def _add_scenario_options(p: argparse.ArgumentParser, *, duration_default: float | None = None) -> None:
    g = p.add_argument_group("scenario")
    g.add_argument("--sigma", type=float, dest="pixel_sigma_px", help="detection centre noise, px (default 1)")
    g.add_argument("--p-detect", type=float, dest="p_detect", help="detection probability (default 0.95)")
    g.add_argument(
        "--clutter", type=float, dest="clutter_per_image", help="false alarms per image, Poisson mean (default 1)"
    )
    g.add_argument("--duration", type=float, dest="duration_s", default=duration_default, help="seconds")
    g.add_argument("--fps", type=float, dest="fps", help="frame rate (default 30)")
    g.add_argument("--drones", type=int, dest="n_drones", help="number of drones")
    g.add_argument("--range", type=_pair, dest="range_m", metavar="LO,HI", help="drone range band from the rig, m")
    g.add_argument(
        "--merge-px", type=float, dest="merge_px", help="drones closer than this in an image merge (default 3)"
    )
    g.add_argument("--drop-prob", type=float, dest="drop_prob", help="probability a camera drops a frame (default 0)")
    g.add_argument(
        "--n-cameras",
        type=int,
        dest="n_cameras",
        help="lightshow-1000: 2 or 3 cameras (default 3); random: 2-6 (default drawn from the seed)",
    )


SCENARIO_KEYS = (
    "pixel_sigma_px",
    "p_detect",
    "clutter_per_image",
    "duration_s",
    "fps",
    "n_drones",
    "range_m",
    "merge_px",
    "drop_prob",
    "n_cameras",
)


def _add_render_options(p: argparse.ArgumentParser, *, demo: bool = False) -> None:
    g = p.add_argument_group("rendered images")
    if not demo:
        g.add_argument(
            "--render",
            action="store_true",
            help="also draw every camera's images (images/<camera>/*.jpg) and render_truth.csv",
        )
    if not demo:
        g.add_argument(
            "--render-format",
            choices=("jpg", "mp4"),
            default="jpg",
            help="jpg: an image folder per camera (default); mp4: video/<camera>.mp4",
        )
    g.add_argument("--sky", choices=SKY_CHOICES, help="sky for every camera (default: drawn from the seed)")
    g.add_argument("--lookalikes", type=int, default=2, help="birds, planes and helicopters per camera (default 2)")
    g.add_argument(
        "--trees",
        choices=("auto", "on", "off"),
        default="auto",
        help="tree lines that hide low drones: in some views drawn from the seed (auto), all, or none",
    )


SKY_CHOICES = ("clear", "hazy", "cloudy", "overcast", "dusk")


def _add_tracker_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("tracker")
    g.add_argument(
        "--pixel-sigma",
        type=float,
        help="detection centre noise, px per axis: a prior for the per-camera noise the tracker estimates "
        f"from the data (default: a weak start at 2; {DETECTOR_PIXEL_SIGMA:g} for boxes the detector "
        "finds in --video/--images); with --pixel-noise fixed, the value used (default 1)",
    )
    g.add_argument(
        "--pixel-noise",
        choices=("auto", "fixed"),
        help="auto (default): estimate each camera's detection noise online from the tracks' innovations; "
        "fixed: take --pixel-sigma as the truth for every camera",
    )
    g.add_argument(
        "--motion",
        choices=("cv", "imm"),
        help="motion model: cv = constant velocity (default), "
        "imm = interacting constant velocity + constant acceleration (manoeuvring drones)",
    )
    g.add_argument(
        "--accel-std",
        type=float,
        help="constant-velocity process noise: white acceleration std, m/s² "
        "when calm (default 0.6 with cv, adapting up to 10x on manoeuvres; 1 with imm)",
    )
    g.add_argument(
        "--adaptive-max",
        type=float,
        help="cv: largest factor the adaptive acceleration level may reach "
        "(default 10; 1 = fixed process noise, and no acceleration estimate)",
    )
    g.add_argument(
        "--accel-tau",
        type=float,
        help="cv: time constant, s, of each track's running acceleration "
        "estimate, fed into its prediction (default 0.3; 0 = off)",
    )
    g.add_argument(
        "--turn-tau",
        type=float,
        help="cv: time constant, s, of each track's turn-rate estimate; the "
        "turning part of its acceleration input turns with its velocity (default 1; 0 = off)",
    )
    g.add_argument("--max-coast", type=float, help="seconds a confirmed track may go unobserved (default 1)")
    g.add_argument(
        "--confirm", type=_m_of_n, metavar="M/N", help="confirmation: M stereo hits in the first N frames (default 3/5)"
    )
    g.add_argument("--reacquire", type=float, help="seconds a lost track stays re-acquirable (default 15)")
    g.add_argument(
        "--drone-size",
        type=_pair,
        metavar="MIN,MAX",
        help="size range of the drones, m; stereo pairs implying sizes far outside start no track (default 0.1,1.0)",
    )
    g.add_argument(
        "--box-size-sigma",
        type=float,
        help="relative std of the detector's box sizes, for the stereo size cue (pairing, crossed and "
        "one-view ghosts); raise it for a detector with noisier boxes (default 0.3; 0 = no size cue)",
    )
    g.add_argument(
        "--max-speed", type=float, help="tracks faster than this (m/s) are deleted as implausible (default 60)"
    )
    g.add_argument("--min-range", type=float, help="new tracks closer than this (m) are rejected (default 0.3)")
    g.add_argument("--max-range", type=float, help="new tracks farther than this (m) are rejected (default 1000)")


def _add_video_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("video input (instead of --detections)")
    g.add_argument(
        "--video",
        action="append",
        default=[],
        type=_named_path,
        metavar="CAMERA=FILE",
        help="a camera's video file; repeat per camera",
    )
    g.add_argument(
        "--images",
        action="append",
        default=[],
        type=_named_path,
        metavar="CAMERA=DIR",
        help="a camera's image sequence folder; repeat per camera",
    )
    g.add_argument("--side-by-side", metavar="LEFT,RIGHT", help="split the one --video into these views")
    g.add_argument(
        "--detector",
        choices=("onnx", "blob"),
        default="onnx",
        help="onnx: a YOLO-family model (default); blob: classical blobs against sky",
    )
    g.add_argument("--model", type=Path, help="ONNX model (default: models/drone_detector.onnx)")
    g.add_argument("--conf", type=float, default=0.25, help="score threshold (default 0.25)")
    g.add_argument("--nms", type=float, default=0.45, help="NMS IoU threshold (default 0.45)")
    _add_resolution_options(g)
    g.add_argument("--classes", type=lambda t: [int(v) for v in t.split(",")], help="class ids to keep, e.g. 0")
    g.add_argument("--threads", type=int, help="inference threads")
    g.add_argument("--video-fps", type=float, help="frame rate of image folders (default: the rig's fps)")


def _add_stream_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("live stream (docs/stream.md)")
    g.add_argument(
        "--stream",
        action="append",
        default=[],
        metavar="SPEC",
        help="send each frame's tracks as it is done: jsonl:PATH, jsonl:- (stdout), udp:HOST:PORT, "
        "sapient:PATH (SAPIENT BSI Flex 335 v2.0, needs --origin); repeatable",
    )
    g.add_argument("--assets", type=Path, help="assets.json: protected zones (CPA/TCPA, entry times, alerts, threat)")
    g.add_argument(
        "--origin", metavar="LAT,LON[,ALT]", help="WGS84 position of the world origin (x east, y north, z up)"
    )
    g.add_argument("--node-id", metavar="UUID", help="SAPIENT node id (default: random per run)")


def _add_resolution_options(g) -> None:
    """--imgsz, --min-drone-px, --tile, --motion-cue: what the detector looks at (detection.sequence)."""
    g.add_argument(
        "--imgsz",
        type=_imgsz,
        default="auto",
        help="whole-frame model input, px, or auto (default): for video, a 640 px whole-frame pass plus "
        "full-resolution windows around recent detections and movers; with --motion-cue off, the input "
        "size that brings a --min-drone-px drone to the model's 8 px",
    )
    g.add_argument(
        "--min-drone-px",
        type=float,
        default=8.0,
        help="smallest drone to find, px (default 8): sizes the input with --motion-cue off",
    )
    g.add_argument(
        "--tile",
        type=int,
        metavar="PX",
        help="slice every image into overlapping full-resolution tiles of PX (a multiple of 32), one NMS",
    )
    g.add_argument(
        "--motion-cue",
        choices=("on", "off"),
        default="on",
        help="video motion cue (default on): movers found, static look-alikes scored down, camera motion compensated",
    )


def _imgsz(text: str) -> str | int:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto or a size in px, got {text!r}") from None
    if not 32 <= value <= 8192:
        raise argparse.ArgumentTypeError(f"expected auto or a size in [32, 8192] px, got {value}")
    return value


def _named_path(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected CAMERA=PATH, got {text!r}")
    return name, Path(path)


def _add_rerun_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Rerun")
    g.add_argument("--rrd", type=Path, help="save a Rerun recording here")
    g.add_argument("--spawn", action="store_true", help="stream live to a spawned Rerun viewer")
    g.add_argument(
        "--connect", metavar="URL", help="stream live to a running viewer (e.g. rerun+http://127.0.0.1:9876/proxy)"
    )
    g.add_argument("--serve", action="store_true", help="host the web viewer on localhost and stream to it")


def _add_eval_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("evaluation")
    g.add_argument("--match-dist", type=float, default=1.0, help="match threshold, m (default 1)")
    g.add_argument(
        "--min-views", type=int, default=1, help="truth rows seen by fewer cameras are 'don't care' (default 1)"
    )
    g.add_argument(
        "--band",
        type=_pair,
        metavar="LO,HI",
        default=(5.7, 7.7),
        help="range band for the headline range error, m (default 5.7,7.7: the paper's)",
    )


def _pair(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI (two numbers), got {text!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise argparse.ArgumentTypeError(f"expected finite LO < HI, got {text!r}")
    return lo, hi


def _m_of_n(text: str) -> tuple[int, int]:
    try:
        m, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected M/N (two integers), got {text!r}") from None
    return m, n
