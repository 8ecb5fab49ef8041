"""Detector figures of issue 4: speed, letterbox round trip, drone-net test mAP, rendered swarm-50.

    python benchmarks/bench_detect.py                      # speed + letterbox round trip
    python benchmarks/bench_detect.py --drone-net DIR      # + mAP@0.5 on the fixed drone-net test split
    python benchmarks/bench_detect.py --rendered           # + rendered swarm-50: recall/precision, images -> tracks MOTA

Speed (target <= 50 ms on 2 CPU cores): one 1920x1080 JPEG, decode + letterbox + inference
+ NMS. Uses --model, else the shipped model, else a synthetic random-weight conv net built
here with onnx.helper (the output then says so: it measures the pipeline only).
The rendered run uses the real CLI (simulate --render, detect, track, eval) in a work folder.
"""

from __future__ import annotations

import argparse
import csv
import json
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
from detection.onnx_yolo import OnnxYoloDetector  # noqa: E402
from detection.render import make_scene, render_frame  # noqa: E402

SHIPPED = ROOT / "models" / "drone_detector.onnx"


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
        nodes += [helper.make_node("Conv", [prev, f"w{k}", f"b{k}"], [f"c{k}"], strides=[2, 2], pads=[1, 1, 1, 1]),
                  helper.make_node("Relu", [f"c{k}"], [f"r{k}"])]
        for j in range(1):  # one extra 3x3 conv per level, like a residual block's worth of compute
            w2 = (rng.standard_normal((c, c, 3, 3)) * np.sqrt(2 / (9 * c))).astype(np.float32)
            inits.append(numpy_helper.from_array(w2, f"w{k}_{j}"))
            nodes += [helper.make_node("Conv", [f"r{k}", f"w{k}_{j}"], [f"e{k}"], pads=[1, 1, 1, 1]),
                      helper.make_node("Relu", [f"e{k}"], [f"q{k}"])]
        prev, c_prev = f"q{k}", c
        feats[2 ** (k + 1)] = (prev, c)
    heads = []
    for s in (8, 16, 32):
        name, c = feats[s]
        inits.append(numpy_helper.from_array((rng.standard_normal((5, c, 1, 1)) * 0.01).astype(np.float32), f"h{s}"))
        inits.append(numpy_helper.from_array(np.array([0, 5, -1], np.int64), f"shape{s}"))
        nodes += [helper.make_node("Conv", [name, f"h{s}"], [f"o{s}"]),
                  helper.make_node("Reshape", [f"o{s}", f"shape{s}"], [f"f{s}"])]
        heads.append(f"f{s}")
    nodes += [helper.make_node("Concat", heads, ["cat"], axis=2),
              helper.make_node("Sigmoid", ["cat"], ["output0"])]
    graph = helper.make_graph(nodes, "synthetic", [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, imgsz, imgsz])],
                              [helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", 5, None])], initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {"swarmtrack_layout": "yolov8", "names": "{0: 'drone'}"})
    onnx.save(model, str(path))
    return path


def speed(model: Path, label: str, args: argparse.Namespace) -> float:
    rng = np.random.default_rng(0)
    scene = make_scene(1920, 1080, rng, kind="cloudy")
    frame = render_frame(scene, rng.uniform(100, 900, (20, 2)) * (1.9, 1), rng.uniform(8, 60, 20), rng.uniform(50, 500, 20), rng)
    ok, jpeg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    det = OnnxYoloDetector(model, imgsz=args.imgsz, threads=args.threads, conf=0.25)
    stages: dict[str, list[float]] = {"decode": [], "preprocess": [], "infer": [], "postprocess": [], "total": []}
    for k in range(args.runs + 3):
        t0 = time.perf_counter()
        image = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        t1 = time.perf_counter()
        blob, maps = det.preprocess([image])
        t2 = time.perf_counter()
        outputs = det._infer(blob)
        t3 = time.perf_counter()
        det.detect_from_outputs(outputs, maps)
        t4 = time.perf_counter()
        if k >= 3:  # warm-up runs dropped
            for name, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)):
                stages[name].append(1000 * dt)
    size_mb = Path(model).stat().st_size / 2**20
    w, h = det.batch_input_size([(1080, 1920)])
    print(f"model: {label} ({size_mb:.2f} MB), --imgsz {args.imgsz} -> input {w}x{h}, threads {args.threads}, "
          f"providers {det.providers}")
    print(f"image: 1920x1080 JPEG ({len(jpeg) / 1024:.0f} KiB), {args.runs} runs, median ms:")
    for name, values in stages.items():
        print(f"  {name:12s} {statistics.median(values):7.2f}")
    total = statistics.median(stages["total"])
    print(f"total {total:.1f} ms per image -> {'meets' if total <= 50 else 'MISSES'} the 50 ms target on this machine")
    return total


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
    print(f"letterbox round trip: max error {worst:.2e} px over 2000 size pairs x 50 points "
          f"-> {'meets' if worst <= 0.01 else 'MISSES'} the 0.01 px target")
    return worst


def drone_net_map(model: Path, folder: Path, args: argparse.Namespace) -> float:
    from detection.drone_net import list_split, load_photo
    from detection.evaluation import average_precision

    test = list_split(folder, args.split_seed)["test"]
    det = OnnxYoloDetector(model, conf=0.001, imgsz=args.drone_net_imgsz, threads=args.threads)
    dets, truths = [], []
    for path in test:
        image, boxes = load_photo(path)
        dets.append(det.detect([image])[0])
        truths.append(boxes)
    ap = average_precision(dets, truths, 0.5)
    print(f"drone-net test split ({len(test)} images, split seed {args.split_seed}, --imgsz {args.drone_net_imgsz}): "
          f"mAP@0.5 {ap:.3f} -> {'meets' if ap >= 0.80 else 'MISSES'} the 0.80 target")
    return ap


def lookalikes(model: Path, args: argparse.Namespace) -> float:
    """Share of birds, planes and helicopters (10-60 px) the model fires on, on drone-free rendered skies."""
    from detection.evaluation import iou_matrix
    from detection.render import LOOKALIKE_KINDS, Lookalike

    rng = np.random.default_rng(11)
    det = OnnxYoloDetector(model, conf=0.25, imgsz=args.rendered_imgsz, threads=args.threads)
    fired = {k: [0, 0] for k in LOOKALIKE_KINDS}
    elsewhere = 0
    for _ in range(args.lookalike_frames):
        scene = make_scene(1920, 1080, rng)
        items = [Lookalike(str(rng.choice(LOOKALIKE_KINDS)), tuple(rng.uniform((60, 60), (1860, 900))),
                           float(np.exp(rng.uniform(np.log(10), np.log(60)))), float(rng.uniform(-0.5, 0.5)))
                 for _ in range(8)]
        image = render_frame(scene, np.zeros((0, 2)), np.zeros(0), np.zeros(0), rng, lookalikes=items).image
        boxes = det.detect([image])[0].boxes_xyxy_px
        around = np.array([[x - s, y - s, x + s, y + s] for (x, y), s in ((it.center_px, 0.6 * it.span_px) for it in items)])
        hit = iou_matrix(boxes, around) > 0.05 if len(boxes) else np.zeros((0, len(items)), bool)
        for j, it in enumerate(items):
            fired[it.kind][0] += int(hit[:, j].any())
            fired[it.kind][1] += 1
        elsewhere += int(np.sum(~hit.any(axis=1)))
    total = sum(v[0] for v in fired.values()) / max(sum(v[1] for v in fired.values()), 1)
    parts = ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in fired.items())
    print(f"look-alikes on drone-free skies ({args.lookalike_frames} frames, --imgsz {args.rendered_imgsz}): "
          f"fired on {total:.1%} ({parts}); {elsewhere} other false alarms")
    return total


def _cli(*argv: str) -> str:
    cmd = [sys.executable, "-m", "swarmtrack.cli", *argv]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr.strip()}")
    return done.stdout


def rendered(model: Path, args: argparse.Namespace) -> dict:
    """Render swarm-50, detect with the model (CLI), score the boxes, track the detections, evaluate."""
    from detection.evaluation import MatchCounts
    from swarmtrack.render_scenario import read_render_truth

    work = Path(args.work)
    flight = work / f"swarm50-seed{args.seed}-{args.duration:g}s-trees-{args.trees}"
    if not (flight / "render_truth.csv").is_file():
        t = time.perf_counter()
        _cli("simulate", "swarm-50", "--seed", str(args.seed), "--duration", str(args.duration), "--render",
             "--trees", args.trees, "--out", str(flight))
        print(f"rendered {flight} in {time.perf_counter() - t:.0f} s")
    det_csv = flight / f"detections_model_{args.rendered_imgsz}.csv"
    sources = [a for cam in ("left", "right") for a in ("--images", f"{cam}={flight / 'images' / cam}")]
    t = time.perf_counter()
    _cli("detect", "--rig", str(flight / "rig.json"), *sources, "--model", str(model), "--imgsz",
         str(args.rendered_imgsz), "--threads", str(args.threads), "--out", str(det_csv), "--progress", "off")
    n_images = 2 * len(list((flight / "images" / "left").glob("*.jpg")))
    print(f"detected {n_images} images at --imgsz {args.rendered_imgsz} in {time.perf_counter() - t:.0f} s")
    truth = read_render_truth(flight / "render_truth.csv")
    dets: dict[tuple[int, str], list[list[float]]] = {}
    with open(det_csv, newline="") as fh:
        for row in csv.DictReader(fh):
            cx, cy, w, h = (float(row[k]) for k in ("cx", "cy", "w", "h"))
            cx, cy = cx + 0.5, cy + 0.5  # detections.csv: OpenCV pixel centres; render_truth.csv: pixel areas
            dets.setdefault((int(row["frame"]), row["camera"]), []).append([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
    side = np.maximum(truth.boxes[:, 2] - truth.boxes[:, 0], truth.boxes[:, 3] - truth.boxes[:, 1])
    counted_all = (side >= 10) & (truth.visible >= 0.5)
    counts = MatchCounts()
    keys = sorted(set(zip(truth.frame.tolist(), truth.camera.tolist())) | set(dets))
    for f, cam in keys:
        rows = (truth.frame == f) & (truth.camera == cam)
        counts.add(np.asarray(dets.get((f, cam), []), float).reshape(-1, 4), truth.boxes[rows], counted_all[rows])
    print(f"rendered swarm-50 boxes (drones >= 10 px and >= 50 % visible; IoU >= 0.3): recall {counts.recall:.3f}, "
          f"precision {counts.precision:.3f} ({counts.tp} hits, {counts.fp} false alarms, {counts.fn} misses) -> "
          f"{'meets' if counts.recall >= 0.95 and counts.precision >= 0.95 else 'MISSES'} the 0.95 / 0.95 target")
    tracks = flight / f"tracks_model_{args.rendered_imgsz}.csv"
    _cli("track", "--rig", str(flight / "rig.json"), "--detections", str(det_csv), "--pixel-sigma", "1.5",
         "--out", str(tracks), "--progress", "off")  # the detector's pixel noise (swarmtrack.cli.DETECTOR_PIXEL_SIGMA)
    report = flight / f"eval_model_{args.rendered_imgsz}.json"
    _cli("eval", "--truth", str(flight / "truth.csv"), "--tracks", str(tracks), "--rig", str(flight / "rig.json"),
         "--json", str(report))
    summary = json.loads(report.read_text())
    print(f"images -> tracks on rendered swarm-50 (seed {args.seed}, {args.duration:g} s, trees {args.trees}): "
          f"MOTA {summary['mota']:.3f}, "
          f"IDF1 {summary['idf1']:.3f}, ID switches {summary['num_switches']}, position RMSE "
          f"{summary['position_rmse_m']:.3f} m -> {'meets' if summary['mota'] >= 0.90 else 'MISSES'} the MOTA 0.90 target")
    return {"recall": counts.recall, "precision": counts.precision, "mota": summary["mota"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--imgsz", type=int, default=640, help="input size for the speed run (default 640)")
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--drone-net", type=Path, help="drone-net folder: also report the test-split mAP@0.5")
    p.add_argument("--drone-net-imgsz", type=int, default=320, help="input size for drone-net photos (default 320)")
    p.add_argument("--split-seed", type=int, default=0, help="seed of the drone-net split (the training script's --seed)")
    p.add_argument("--rendered", action="store_true", help="also run the rendered swarm-50 figures")
    p.add_argument("--rendered-imgsz", type=int, default=1920, help="input size for rendered 1920x1080 frames")
    p.add_argument("--seed", type=int, default=1, help="swarm-50 seed (default 1)")
    p.add_argument("--duration", type=float, default=10.0, help="swarm-50 seconds (default 10)")
    p.add_argument("--trees", choices=("auto", "on", "off"), default="off",
                   help="tree lines in the rendered swarm-50 (default off: the scenario as designed, every drone "
                        "in both views; auto draws them in some views and hides low drones)")
    p.add_argument("--lookalike-frames", type=int, default=30, help="drone-free frames with 8 look-alikes each")
    p.add_argument("--work", default="/tmp/swarmtrack-bench-detect", help="folder for rendered flights (reused)")
    args = p.parse_args()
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
    if args.rendered:
        lookalikes(model, args)
        rendered(model, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
