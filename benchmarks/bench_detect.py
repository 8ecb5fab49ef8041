"""Detector figures of issues 4 and 14: speed, letterbox round trip, and on each labelled set the
three detection figures (centre-hit AP, false detections per drone-free frame, IoU AP).

    python benchmarks/bench_detect.py                      # speed + letterbox round trip
    python benchmarks/bench_detect.py --drone-net DIR      # + the drone-net test split (mAP@0.5 and the rest)
    python benchmarks/bench_detect.py --rendered           # + rendered swarm-50: the three figures, images -> tracks MOTA
    python benchmarks/bench_detect.py --real DIR           # + a real labelled split (YOLO frames per clip, see
                                                           #   training/real_data.py)
    python benchmarks/bench_detect.py ... --json PATH      # also every figure as JSON (benchmarks/figures.py)

Speed (target <= 50 ms per 1920x1080 frame on 2 CPU cores at the default setting): decode +
preprocess + inference + NMS of one camera's frame of a rendered 1080p sequence, at the CLI's
default (``--imgsz auto``: ``detection.sequence.SequenceDetector``, motion cue included), beside
one plain 640 px pass and one full-resolution pass measured in the same run (on a shared machine
the ratio to the 640 px pass is steadier than the milliseconds). Uses --model, else the shipped
model, else a synthetic random-weight conv net built here with onnx.helper (the output then says so).
The rendered run uses the real CLI (simulate --render, detect, track, eval) in a work folder.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.figures_provenance import provenance  # noqa: E402
from detection.onnx_yolo import OnnxYoloDetector  # noqa: E402
from detection.render import make_scene, render_frame  # noqa: E402

SHIPPED = ROOT / "models" / "drone_detector.onnx"
# Every figure measured, at full precision, by section (written by --json).
FIGURES: dict = {}


def synthetic_model(path: Path, imgsz: int, widths=(16, 32, 64, 96, 128)) -> Path:
    """A YOLOv8-layout conv net (stride-2 3x3 convs to /32, then 1x1 heads at /8, /16, /32), random weights."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(0)
    nodes, inits, prev, c_prev = [], [], "images", 3
    feats = {}
    for k, c in enumerate(widths):
        w = (rng.standard_normal((c, c_prev, 3, 3)) * np.sqrt(2 / (9 * c_prev))).astype(np.float32)
        inits += [numpy_helper.from_array(w, f"w{k}"), numpy_helper.from_array(np.zeros(c, np.float32), f"b{k}")]
        nodes += [
            helper.make_node("Conv", [prev, f"w{k}", f"b{k}"], [f"c{k}"], strides=[2, 2], pads=[1, 1, 1, 1]),
            helper.make_node("Relu", [f"c{k}"], [f"r{k}"]),
        ]
        for j in range(1):  # one extra 3x3 conv per level, like a residual block's worth of compute
            w2 = (rng.standard_normal((c, c, 3, 3)) * np.sqrt(2 / (9 * c))).astype(np.float32)
            inits.append(numpy_helper.from_array(w2, f"w{k}_{j}"))
            nodes += [
                helper.make_node("Conv", [f"r{k}", f"w{k}_{j}"], [f"e{k}"], pads=[1, 1, 1, 1]),
                helper.make_node("Relu", [f"e{k}"], [f"q{k}"]),
            ]
        prev, c_prev = f"q{k}", c
        feats[2 ** (k + 1)] = (prev, c)
    heads = []
    for s in (8, 16, 32):
        name, c = feats[s]
        inits.append(numpy_helper.from_array((rng.standard_normal((5, c, 1, 1)) * 0.01).astype(np.float32), f"h{s}"))
        inits.append(numpy_helper.from_array(np.array([0, 5, -1], np.int64), f"shape{s}"))
        nodes += [
            helper.make_node("Conv", [name, f"h{s}"], [f"o{s}"]),
            helper.make_node("Reshape", [f"o{s}", f"shape{s}"], [f"f{s}"]),
        ]
        heads.append(f"f{s}")
    nodes += [helper.make_node("Concat", heads, ["cat"], axis=2), helper.make_node("Sigmoid", ["cat"], ["output0"])]
    graph = helper.make_graph(
        nodes,
        "synthetic",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, imgsz, imgsz])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", 5, None])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {"swarmtrack_layout": "yolov8", "names": "{0: 'drone'}"})
    onnx.save(model, str(path))
    return path


def _sequence_jpegs(n: int) -> list[bytes]:
    """``n`` JPEG frames (90 %) of one 1920x1080 camera watching 20 drones of 8-60 px fly across a cloudy sky."""
    rng = np.random.default_rng(0)
    scene = make_scene(1920, 1080, rng, kind="cloudy")
    start = rng.uniform((100, 100), (1800, 900), (20, 2))
    velocity = rng.uniform(-4, 4, (20, 2))  # px per frame
    spans, depths = rng.uniform(8, 60, 20), rng.uniform(50, 500, 20)
    out = []
    for k in range(n):
        frame = render_frame(scene, start + k * velocity, spans, depths, np.random.default_rng(k))
        out.append(cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    return out


def speed(model: Path, label: str, args: argparse.Namespace) -> float:
    """Median ms per frame of the default sequence detector, one 640 px pass and one full-resolution pass."""
    from detection.sequence import SequenceConfig, SequenceDetector

    jpegs = _sequence_jpegs(args.runs + 8)
    plain = OnnxYoloDetector(model, imgsz=640, threads=args.threads, conf=0.25)
    full = OnnxYoloDetector(model, imgsz="auto", threads=args.threads, conf=0.25)
    default = SequenceDetector(OnnxYoloDetector(model, imgsz=640, threads=args.threads, conf=0.25), SequenceConfig())
    times: dict[str, list[float]] = {"default (auto, sequence)": [], "one 640 px pass": [], "full resolution": []}
    for k, jpeg in enumerate(jpegs):
        for name, det in zip(times, (default, plain, full)):
            if name == "full resolution" and k % 4:
                continue  # the slow one on every fourth frame only
            t0 = time.perf_counter()
            image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            det.detect([image])
            if k >= 8:  # warm-up and the background forming (full resolution) dropped
                times[name].append(1000 * (time.perf_counter() - t0))
    size_mb = Path(model).stat().st_size / 2**20
    print(f"model: {label} ({size_mb:.2f} MB), threads {args.threads}, providers {plain.providers}")
    print("1920x1080 JPEG sequence, decode + preprocess + inference + NMS (+ motion), median ms per frame:")
    med = {name: statistics.median(v) for name, v in times.items() if v}
    for name, value in med.items():
        print(f"  {name:26s} {value:7.1f}  ({value / med['one 640 px pass']:.2f} x the 640 px pass)")
    total = med["default (auto, sequence)"]
    FIGURES["speed"] = {
        "model": label,
        "model_mb": size_mb,
        "threads": args.threads,
        "frames": len(jpegs) - 8,
        "median_ms": med,
        "default_ms": total,
        "target_ms": 50.0,
        "load_average_1min": os.getloadavg()[0],
        "providers": list(plain.providers),
    }
    print(
        f"default: {total:.1f} ms per frame -> {'meets' if total <= 50 else 'MISSES'} the 50 ms target on this machine "
        f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    )
    return total


def print_scores(name: str, scores) -> None:
    """The three figures of issue 14 (and recall at the threshold) for one labelled set."""
    fp = (
        "n/a (no drone-free frames)"
        if np.isnan(scores.false_per_empty_frame)
        else f"{scores.false_per_empty_frame:.2f}"
    )
    print(
        f"{name} ({scores.frames} frames, {scores.empty_frames} drone-free, {scores.labels} drones): "
        f"centre-hit AP {scores.centre_ap:.3f}, IoU>=0.5 AP {scores.iou_ap:.3f}, false detections per drone-free "
        f"frame at {scores.threshold:g}: {fp}; at {scores.threshold:g} recall {scores.recall:.3f} "
        f"(drones >= {scores.min_size_px:g} px: {scores.recall_min_size:.3f}), precision {scores.precision:.3f}"
    )


def letterbox_round_trip() -> float:
    """Largest |raw -> input -> raw| error (px) over random image sizes, input sizes and points."""
    from detection.postprocess import letterbox_params

    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(2000):
        raw = (int(rng.integers(16, 4000)), int(rng.integers(16, 4000)))
        inp = (int(rng.integers(1, 64)) * 32, int(rng.integers(1, 64)) * 32)
        lb = letterbox_params(raw, inp)
        pts = rng.uniform(0, 1, (50, 2)) * raw
        worst = max(worst, float(np.max(np.abs(lb.to_raw(lb.to_input(pts)) - pts))))
    FIGURES["letterbox"] = {"max_error_px": worst, "size_pairs": 2000, "points": 50, "target_px": 0.01}
    print(
        f"letterbox round trip: max error {worst:.2e} px over 2000 size pairs x 50 points "
        f"-> {'meets' if worst <= 0.01 else 'MISSES'} the 0.01 px target"
    )
    return worst


def drone_net_map(model: Path, folder: Path, args: argparse.Namespace) -> float:
    from detection.drone_net import list_split, load_photo
    from detection.evaluation import average_precision, score_detections

    test = list_split(folder, args.split_seed)["test"]
    det = OnnxYoloDetector(model, conf=0.001, imgsz=args.drone_net_imgsz, threads=args.threads)
    dets, truths = [], []
    for path in test:
        image, boxes = load_photo(path)
        dets.append(det.detect([image])[0])
        truths.append(boxes)
    ap = average_precision(dets, truths, 0.5)
    print(
        f"drone-net test split ({len(test)} images, split seed {args.split_seed}, --imgsz {args.drone_net_imgsz}): "
        f"mAP@0.5 {ap:.3f} -> {'meets' if ap >= 0.90 else 'MISSES'} the 0.90 target"
    )
    scores = score_detections(dets, truths, threshold=0.25)
    FIGURES["drone_net"] = {
        "images": len(test),
        "split_seed": args.split_seed,
        "imgsz": args.drone_net_imgsz,
        "map50": ap,
        "scores": dataclasses.asdict(scores),
    }
    print_scores("drone-net test split", scores)
    return ap


def lookalikes(model: Path, args: argparse.Namespace) -> float:
    """Share of birds, planes and helicopters (10-60 px) the model fires on, on drone-free rendered skies."""
    from detection.evaluation import iou_matrix
    from detection.render import LOOKALIKE_KINDS, Lookalike

    rng = np.random.default_rng(11)
    det = OnnxYoloDetector(model, conf=0.25, imgsz=_imgsz(args.rendered_imgsz), threads=args.threads)
    fired = {k: [0, 0] for k in LOOKALIKE_KINDS}
    elsewhere = 0
    for _ in range(args.lookalike_frames):
        scene = make_scene(1920, 1080, rng)
        items = [
            Lookalike(
                str(rng.choice(LOOKALIKE_KINDS)),
                tuple(rng.uniform((60, 60), (1860, 900))),
                float(np.exp(rng.uniform(np.log(10), np.log(60)))),
                float(rng.uniform(-0.5, 0.5)),
            )
            for _ in range(8)
        ]
        image = render_frame(scene, np.zeros((0, 2)), np.zeros(0), np.zeros(0), rng, lookalikes=items).image
        boxes = det.detect([image])[0].boxes_xyxy_px
        around = np.array(
            [[x - s, y - s, x + s, y + s] for (x, y), s in ((it.center_px, 0.6 * it.span_px) for it in items)]
        )
        hit = iou_matrix(boxes, around) > 0.05 if len(boxes) else np.zeros((0, len(items)), bool)
        for j, it in enumerate(items):
            fired[it.kind][0] += int(hit[:, j].any())
            fired[it.kind][1] += 1
        elsewhere += int(np.sum(~hit.any(axis=1)))
    total = sum(v[0] for v in fired.values()) / max(sum(v[1] for v in fired.values()), 1)
    FIGURES["lookalikes"] = {
        "frames": args.lookalike_frames,
        "imgsz": args.rendered_imgsz,
        "fired": {k: {"fired": v[0], "shown": v[1]} for k, v in fired.items()},
        "fired_share": total,
        "other_false_alarms": elsewhere,
        "false_per_frame": (sum(v[0] for v in fired.values()) + elsewhere) / args.lookalike_frames,
    }
    parts = ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in fired.items())
    print(
        f"look-alikes on drone-free skies ({args.lookalike_frames} frames, --imgsz {args.rendered_imgsz}): "
        f"fired on {total:.1%} ({parts}); {elsewhere} other false alarms; false detections per drone-free frame "
        f"at 0.25: {(sum(v[0] for v in fired.values()) + elsewhere) / args.lookalike_frames:.2f}"
    )
    return total


def _imgsz(text: str) -> int | str:
    return text if text == "auto" else int(text)


def _cli(*argv: str) -> str:
    cmd = [sys.executable, "-m", "swarmtrack.cli", *argv]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr.strip()}")
    return done.stdout


def rendered(model: Path, args: argparse.Namespace) -> dict:
    """Render swarm-50, detect with the model (CLI), score the boxes, track the detections, evaluate."""
    from detection.evaluation import MatchCounts, score_detections
    from detection.types import Detections2D
    from swarmtrack.render_scenario import read_render_truth

    work = Path(args.work)
    flight = work / f"swarm50-seed{args.seed}-{args.duration:g}s-trees-{args.trees}"
    if not (flight / "render_truth.csv").is_file():
        t = time.perf_counter()
        _cli(
            "simulate",
            "swarm-50",
            "--seed",
            str(args.seed),
            "--duration",
            str(args.duration),
            "--render",
            "--trees",
            args.trees,
            "--out",
            str(flight),
        )
        print(f"rendered {flight} in {time.perf_counter() - t:.0f} s")
    det_csv = flight / f"detections_model_{args.rendered_imgsz}.csv"
    sources = [a for cam in ("left", "right") for a in ("--images", f"{cam}={flight / 'images' / cam}")]
    t = time.perf_counter()
    _cli(
        "detect",
        "--rig",
        str(flight / "rig.json"),
        *sources,
        "--model",
        str(model),
        "--imgsz",
        str(args.rendered_imgsz),
        "--threads",
        str(args.threads),
        "--out",
        str(det_csv),
        "--progress",
        "off",
        *(["--motion-cue", "off"] if args.no_motion else []),
    )
    n_images = 2 * len(list((flight / "images" / "left").glob("*.jpg")))
    print(f"detected {n_images} images at --imgsz {args.rendered_imgsz} in {time.perf_counter() - t:.0f} s")
    truth = read_render_truth(flight / "render_truth.csv")
    dets: dict[tuple[int, str], list[list[float]]] = {}
    det_scores: dict[tuple[int, str], list[float]] = {}
    with open(det_csv, newline="") as fh:
        for row in csv.DictReader(fh):
            cx, cy, w, h = (float(row[k]) for k in ("cx", "cy", "w", "h"))
            cx, cy = cx + 0.5, cy + 0.5  # detections.csv: OpenCV pixel centres; render_truth.csv: pixel areas
            dets.setdefault((int(row["frame"]), row["camera"]), []).append(
                [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]
            )
            det_scores.setdefault((int(row["frame"]), row["camera"]), []).append(float(row["score"]))
    side = np.maximum(truth.boxes[:, 2] - truth.boxes[:, 0], truth.boxes[:, 3] - truth.boxes[:, 1])
    counted_all = (side >= 10) & (truth.visible >= 0.5)
    counts = MatchCounts()
    keys = sorted(set(zip(truth.frame.tolist(), truth.camera.tolist())) | set(dets))
    per_frame, labels = [], []
    for f, cam in keys:
        rows = (truth.frame == f) & (truth.camera == cam)
        boxes = np.asarray(dets.get((f, cam), []), float).reshape(-1, 4)
        counts.add(boxes, truth.boxes[rows], counted_all[rows])
        per_frame.append(
            Detections2D(boxes, np.asarray(det_scores.get((f, cam), []), float), np.zeros(len(boxes), np.int64))
        )
        labels.append(truth.boxes[rows & (truth.visible >= 0.5)])
    rendered_scores = score_detections(per_frame, labels, threshold=0.25)
    print_scores("rendered swarm-50 (labels: drones >= 50 % visible)", rendered_scores)
    print(
        f"rendered swarm-50 boxes (drones >= 10 px and >= 50 % visible; IoU >= 0.3): recall {counts.recall:.3f}, "
        f"precision {counts.precision:.3f} ({counts.tp} hits, {counts.fp} false alarms, {counts.fn} misses) -> "
        f"{'meets' if counts.recall >= 0.95 and counts.precision >= 0.95 else 'MISSES'} the 0.95 / 0.95 target"
    )
    tracks = flight / f"tracks_model_{args.rendered_imgsz}.csv"
    _cli(
        "track",
        "--rig",
        str(flight / "rig.json"),
        "--detections",
        str(det_csv),
        "--pixel-sigma",
        "1.5",
        "--out",
        str(tracks),
        "--progress",
        "off",
    )  # the detector's pixel noise (swarmtrack.cli.parser.DETECTOR_PIXEL_SIGMA)
    report = flight / f"eval_model_{args.rendered_imgsz}.json"
    _cli(
        "eval",
        "--truth",
        str(flight / "truth.csv"),
        "--tracks",
        str(tracks),
        "--rig",
        str(flight / "rig.json"),
        "--json",
        str(report),
    )
    summary = json.loads(report.read_text())
    print(
        f"images -> tracks on rendered swarm-50 (seed {args.seed}, {args.duration:g} s, trees {args.trees}): "
        f"MOTA {summary['mota']:.3f}, "
        f"IDF1 {summary['idf1']:.3f}, ID switches {summary['num_switches']}, position RMSE "
        f"{summary['position_rmse_m']:.3f} m -> {'meets' if summary['mota'] >= 0.95 else 'MISSES'} the MOTA 0.95 target"
    )
    FIGURES["rendered"] = {
        "scenario": "swarm-50",
        "seed": args.seed,
        "duration_s": args.duration,
        "trees": args.trees,
        "imgsz": args.rendered_imgsz,
        "motion_cue": not args.no_motion,
        "images": n_images,
        "boxes": {
            "recall": counts.recall,
            "precision": counts.precision,
            "tp": counts.tp,
            "fp": counts.fp,
            "fn": counts.fn,
            "min_side_px": 10,
            "min_visible": 0.5,
            "iou": 0.3,
        },
        "scores": dataclasses.asdict(rendered_scores),
        "tracker_pixel_sigma_px": 1.5,
        "tracks": {k: summary[k] for k in ("mota", "idf1", "num_switches", "position_rmse_m") if k in summary},
    }
    return {"recall": counts.recall, "precision": counts.precision, "mota": summary["mota"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--imgsz", type=int, default=640, help="input size for the speed run (default 640)")
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--drone-net", type=Path, help="drone-net folder: also report the test-split mAP@0.5")
    p.add_argument("--drone-net-imgsz", type=int, default=320, help="input size for drone-net photos (default 320)")
    p.add_argument(
        "--split-seed", type=int, default=0, help="seed of the drone-net split (the training script's --seed)"
    )
    p.add_argument("--rendered", action="store_true", help="also run the rendered swarm-50 figures")
    p.add_argument("--rendered-imgsz", default="auto", help="--imgsz for rendered 1920x1080 frames (default auto)")
    p.add_argument("--no-motion", action="store_true", help="rendered run with --motion-cue off")
    p.add_argument("--real", type=Path, help="real labelled clips (detection.clips layout): the test clips' figures")
    p.add_argument("--real-seed", type=int, default=0, help="seed of the split by clip")
    p.add_argument("--seed", type=int, default=1, help="swarm-50 seed (default 1)")
    p.add_argument("--duration", type=float, default=10.0, help="swarm-50 seconds (default 10)")
    p.add_argument(
        "--trees",
        choices=("auto", "on", "off"),
        default="off",
        help="tree lines in the rendered swarm-50 (default off: the scenario as designed, every drone "
        "in both views; auto draws them in some views and hides low drones)",
    )
    p.add_argument("--lookalike-frames", type=int, default=30, help="drone-free frames with 8 look-alikes each")
    p.add_argument("--work", default="/tmp/swarmtrack-bench-detect", help="folder for rendered flights (reused)")
    p.add_argument("--json", type=Path, help="also write every figure here (read by benchmarks/figures.py)")
    args = p.parse_args()
    started = provenance()
    tmp = tempfile.TemporaryDirectory()
    if args.model:
        model, label = args.model, f"given model {args.model}"
    elif SHIPPED.is_file():
        model, label = SHIPPED, f"shipped model {SHIPPED.relative_to(ROOT)}"
    else:
        model = synthetic_model(Path(tmp.name) / "synthetic.onnx", args.imgsz)
        label = "SYNTHETIC random-weight conv net (no trained model yet; 16-128 channels, strides 8/16/32)"
    speed(model, label, args)
    letterbox_round_trip()
    if args.drone_net:
        drone_net_map(model, args.drone_net, args)
    if args.real:
        real_clips(model, args)
    if args.rendered:
        lookalikes(model, args)
        rendered(model, args)
    if args.json is not None:
        from swarmtrack.io import write_json_atomic

        write_json_atomic(args.json, {"benchmark": "bench_detect", "quick": False, "provenance": started, **FIGURES})
    return 0


def real_clips(model: Path, args: argparse.Namespace) -> None:
    """The three figures on the test clips of a real labelled set, each clip read in order as video
    (the default sequence detector) and, for comparison, frame by frame at the single-image default."""
    from detection.clips import list_clips, load_frame
    from detection.evaluation import score_detections
    from detection.sequence import SequenceConfig, SequenceDetector

    clips = list_clips(args.real, args.real_seed)["test"]
    if not clips:
        print(f"real test split: no test clips in {args.real}")
        return
    for name, make in (
        (
            "video default",
            lambda: SequenceDetector(
                OnnxYoloDetector(model, imgsz=640, threads=args.threads, conf=0.05), SequenceConfig(conf=0.05)
            ),
        ),
        ("single-image auto", lambda: OnnxYoloDetector(model, imgsz="auto", threads=args.threads, conf=0.05)),
    ):
        dets, truths = [], []
        for clip in clips:
            det = make()  # a fresh background per clip
            for frame in clip.frames:
                image, boxes = load_frame(frame)
                dets.append(det.detect([image])[0])
                truths.append(boxes)
        scores = score_detections(dets, truths, threshold=0.25)
        FIGURES.setdefault("real", []).append(
            {"clips": len(clips), "detector": name, "scores": dataclasses.asdict(scores)}
        )
        print_scores(f"real test split, {len(clips)} clips, {name}", scores)


if __name__ == "__main__":
    raise SystemExit(main())
