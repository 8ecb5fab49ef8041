"""Detector speed: one 1920x1080 image, JPEG decode + letterbox + inference + NMS, on N threads.

Target (issue 4): <= 50 ms on 2 CPU cores. Uses the model given with --model, else the
shipped model if it exists, else a synthetic conv net built here with onnx.helper (its
weights are random: the figure then measures the pipeline and a model of that size only,
and the output says so).

    python benchmarks/bench_detect.py [--model PATH.onnx] [--threads 2] [--imgsz 640] [--runs 30]
"""

from __future__ import annotations

import argparse
import statistics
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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--imgsz", type=int, default=640)
    p.add_argument("--runs", type=int, default=30)
    args = p.parse_args()
    tmp = tempfile.TemporaryDirectory()
    if args.model:
        model, label = args.model, f"given model {args.model}"
    elif SHIPPED.is_file():
        model, label = SHIPPED, f"shipped model {SHIPPED.relative_to(ROOT)}"
    else:
        model = synthetic_model(Path(tmp.name) / "synthetic.onnx", args.imgsz)
        label = "SYNTHETIC random-weight conv net (no trained model yet; 16-128 channels, strides 8/16/32)"
    rng = np.random.default_rng(0)
    scene = make_scene(1920, 1080, rng, kind="cloudy")
    frame = render_frame(scene, rng.uniform(100, 900, (20, 2)) * (1.9, 1), rng.uniform(8, 60, 20), rng.uniform(50, 500, 20), rng)
    ok, jpeg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    det = OnnxYoloDetector(model, imgsz=args.imgsz, threads=args.threads, conf=0.25)
    stages = {"decode": [], "preprocess": [], "infer": [], "postprocess": [], "total": []}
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
    print(f"model: {label} ({size_mb:.2f} MB), input {det.input_size}, threads {args.threads}, providers {det.providers}")
    print(f"image: 1920x1080 JPEG ({len(jpeg) / 1024:.0f} KiB), {args.runs} runs, median ms:")
    for name, values in stages.items():
        print(f"  {name:12s} {statistics.median(values):7.2f}")
    total = statistics.median(stages["total"])
    print(f"total {total:.1f} ms per image -> {'meets' if total <= 50 else 'MISSES'} the 50 ms target on this machine")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
