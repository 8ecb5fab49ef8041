"""Real training data for the drone detector: clips from labelled frames, and hard negatives.

Two steps, both re-runnable from the sources (nothing fetched is kept in git):

``clips``  turn a folder of YOLO-labelled frames (``images/`` + ``labels/``, e.g. an export of a
           labelled video set) into the clip layout of ``detection.clips``: frames are grouped into
           clips by a regular expression on the file name (its first group is the clip, e.g. the
           video id), so the split by clip keeps every frame of a video on one side. A
           ``source.txt`` with the source and its licence goes into each clip.

``mine``   hard negatives: run a detector over the *training* clips and cut out what it fires on
           that no drone label holds (horizon houses, trees, birds, planes, glare), plus every
           labelled look-alike (classes other than 0). Patches (with context) go to a folder that
           ``train_detector.py --negatives`` pastes, unlabelled, into training samples.

    python training/real_data.py clips --frames DIR --clip-regex '^(.+?)_\\d+$' --source 'NAME, LICENCE' --out /work/data/real
    python training/real_data.py mine --clips /work/data/real --model models/drone_detector.onnx --out /work/data/negatives

Test and validation clips are never mined (their frames are never seen in training).
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from detection.clips import SUFFIXES, list_clips, load_frame, lookalikes  # noqa: E402
from detection.errors import DetectionError  # noqa: E402
from detection.evaluation import centre_inside, iou_matrix  # noqa: E402


def group_frames(frames_dir: Path, clip_regex: str) -> dict[str, list[Path]]:
    """Image files of ``frames_dir/images`` grouped by the first group of ``clip_regex`` on the stem."""
    try:
        pattern = re.compile(clip_regex)
    except re.error as err:
        raise DetectionError(f"--clip-regex {clip_regex!r}: {err}") from None
    images = sorted(p for p in (Path(frames_dir) / "images").glob("*") if p.suffix.lower() in SUFFIXES)
    if not images:
        raise DetectionError(f"{frames_dir}/images: no frames")
    groups: dict[str, list[Path]] = {}
    for p in images:
        m = pattern.match(p.stem)
        if m is None or not m.groups():
            raise DetectionError(f"{p.name}: --clip-regex {clip_regex!r} gives no clip name (it needs one group)")
        groups.setdefault(m.group(1), []).append(p)
    return groups


def write_clips(frames_dir: Path, clip_regex: str, out: Path, source: str) -> int:
    """Copy frames and labels into ``out/<clip>/images|labels``; returns the number of clips."""
    groups = group_frames(frames_dir, clip_regex)
    for clip, files in groups.items():
        for sub in ("images", "labels"):
            (out / clip / sub).mkdir(parents=True, exist_ok=True)
        for p in files:
            shutil.copy2(p, out / clip / "images" / p.name)
            label = Path(frames_dir) / "labels" / f"{p.stem}.txt"
            (out / clip / "labels" / f"{p.stem}.txt").write_text(label.read_text() if label.is_file() else "")
        (out / clip / "source.txt").write_text(source + "\n")
    return len(groups)


def negative_boxes(det_boxes: np.ndarray, drone_boxes: np.ndarray) -> np.ndarray:
    """Detections (K, 4) that are not on a drone: no drone label holds their centre or overlaps them."""
    det_boxes = np.asarray(det_boxes, np.float64).reshape(-1, 4)
    if len(drone_boxes) == 0 or len(det_boxes) == 0:
        return det_boxes
    on = centre_inside((det_boxes[:, :2] + det_boxes[:, 2:]) / 2, drone_boxes).any(axis=1)
    on |= (iou_matrix(det_boxes, drone_boxes) > 0.05).any(axis=1)
    return det_boxes[~on]


def cut_patch(image: np.ndarray, box: np.ndarray, *, context: float = 1.5, max_px: int = 96) -> np.ndarray | None:
    """The box grown by ``context`` each side (its own size times), at most ``max_px`` on its long side."""
    x1, y1, x2, y2 = box
    w, h = max(x2 - x1, 2.0), max(y2 - y1, 2.0)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    half_w, half_h = w * (0.5 + context), h * (0.5 + context)
    c0, r0 = int(max(0, cx - half_w)), int(max(0, cy - half_h))
    c1, r1 = int(min(image.shape[1], cx + half_w)), int(min(image.shape[0], cy + half_h))
    if c1 - c0 < 4 or r1 - r0 < 4:
        return None
    patch = image[r0:r1, c0:c1]
    scale = min(1.0, max_px / max(patch.shape[:2]))
    return cv2.resize(patch, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else patch.copy()


def mine(clips_root: Path, model: Path, out: Path, *, seed: int, conf: float, threads: int, every: int) -> int:
    """Hard-negative patches from the training clips; returns how many were written."""
    from detection.onnx_yolo import OnnxYoloDetector

    det = OnnxYoloDetector(model, conf=conf, imgsz="auto", threads=threads)
    out.mkdir(parents=True, exist_ok=True)
    written = 0
    for clip in list_clips(clips_root, seed)["train"]:
        for frame in clip.frames[::every]:
            image, drones = load_frame(frame)
            boxes = negative_boxes(det.detect([image])[0].boxes_xyxy_px, drones)
            boxes = np.concatenate([boxes, lookalikes(frame, image.shape[1], image.shape[0])])
            for j, box in enumerate(boxes):
                patch = cut_patch(image, box)
                if patch is not None:
                    cv2.imwrite(str(out / f"{clip.name}_{frame.stem}_{j}.png"), patch)
                    written += 1
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="step", required=True)
    c = sub.add_parser("clips", help="YOLO-labelled frames -> the clip layout")
    c.add_argument("--frames", type=Path, required=True, help="folder with images/ and labels/")
    c.add_argument("--clip-regex", required=True, help="regular expression on the file stem; group 1 = the clip")
    c.add_argument("--source", required=True, help="where the frames come from and their licence (kept per clip)")
    c.add_argument("--out", type=Path, required=True)
    m = sub.add_parser("mine", help="hard negatives from the training clips")
    m.add_argument("--clips", type=Path, required=True)
    m.add_argument("--model", type=Path, default=ROOT / "models" / "drone_detector.onnx")
    m.add_argument("--out", type=Path, required=True)
    m.add_argument("--seed", type=int, default=0, help="the split's seed (as for training)")
    m.add_argument("--conf", type=float, default=0.25)
    m.add_argument("--threads", type=int, default=1)
    m.add_argument("--every", type=int, default=5, help="mine every N-th frame (neighbours look alike)")
    args = p.parse_args(argv)
    try:
        if args.step == "clips":
            print(f"{write_clips(args.frames, args.clip_regex, args.out, args.source)} clips -> {args.out}")
        else:
            n = mine(
                args.clips, args.model, args.out, seed=args.seed, conf=args.conf, threads=args.threads, every=args.every
            )
            print(f"{n} hard-negative patches -> {args.out}")
    except DetectionError as err:
        print(f"real_data: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
