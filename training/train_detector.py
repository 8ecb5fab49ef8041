"""Train swarmtrack's small single-class drone detector (PyTorch; CPU, or a CUDA GPU with ``--device``) and export it to ONNX.

Data: the drone-net photos (github.com/chuanenlin/drone-net: ``images/*.jpg`` with YOLO
labels ``normalized-labels/*.txt`` = ``class cx cy w h`` as fractions, or ``labels/*.txt``
in pixels) plus rendered sky scenes (``detection.render``) with small far drones and
look-alikes (birds, planes, helicopters) left unlabelled as negatives. A fixed 15 % of
drone-net is the test split, chosen by a seeded hash of each file name, so it never
depends on listing order and the model never sees it.

The model is anchor-free (FCOS/YOLOX-like) with heads at strides 8, 16 and 32 and exports
in the YOLOv8 layout ``[B, 5, N]`` (cx, cy, w, h in input pixels, drone score), which
``detection.OnnxYoloDetector`` reads. Preprocessing is ``detection.postprocess.letterbox``,
the same function the detector uses.

Example (the full run; the smoke test used ``--tiny --epochs 1 --max-images 24``)::

    python training/train_detector.py --drone-net /data/drone-net --out runs/drone \
        --epochs 60 --imgsz 640 --batch 16 --export models/drone_detector.onnx --card docs/model_card.md

Real video (``--real DIR``, the clip layout of ``detection.clips``; made by ``training/real_data.py``):
full-resolution crops of the *training* clips' frames (a fixed share ``--real-frac`` of samples;
drone-free frames included, as negatives), split by clip with ``--real-seed`` so validation and
test clips are never seen. Hard negatives (``--negatives DIR``: patches ``real_data.py mine``
cut from training clips) are pasted, unlabelled, into ``--neg-frac`` of all samples.

Needs the ``[train]`` extra: ``torch`` and ``onnx``. Training resumes from ``<out>/last.pt`` (``--resume``),
also on other hardware; ``--device auto`` (default) uses a CUDA GPU when torch sees one, and the model
card names the hardware each part of the run used. The runtime never needs torch.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from detection.clips import list_clips, load_frame  # noqa: E402
from detection.drone_net import list_split, load_photo  # noqa: E402
from detection.errors import DetectionError  # noqa: E402
from detection.evaluation import MatchCounts, average_precision  # noqa: E402
from detection.onnx_yolo import OnnxYoloDetector  # noqa: E402
from detection.postprocess import letterbox  # noqa: E402
from detection.render import LOOKALIKE_KINDS, Lookalike, make_scene, render_frame  # noqa: E402

STRIDES = (8, 16, 32)
# an object belongs to a head when its longer side (input px) lies in that head's range
SIZE_RANGES = ((0.0, 96.0), (48.0, 192.0), (128.0, 1e9))


# ---------------------------------------------------------------------------------------------- data
def list_drone_net(folder: Path, seed: int) -> dict[str, list[Path]]:
    try:
        return list_split(folder, seed)
    except DetectionError as err:
        raise SystemExit(str(err)) from None


class Synth:
    """Rendered sky scenes with small drones and look-alikes; a pool of skies is reused (rendering a sky is slow)."""

    def __init__(self, imgsz: int, rng: np.random.Generator, pool: int = 12) -> None:
        self.imgsz, self.rng = imgsz, rng
        self.scenes = [make_scene(imgsz, imgsz, rng) for _ in range(pool)]

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        rng, n = self.rng, int(self.rng.integers(0, 9))
        scene = self.scenes[int(rng.integers(len(self.scenes)))]
        spans = np.exp(rng.uniform(np.log(4), np.log(70), n))
        centers = rng.uniform(0.05, 0.95, (n, 2)) * self.imgsz
        depths = rng.uniform(30, 1500, n)
        looks = [
            Lookalike(
                str(rng.choice(LOOKALIKE_KINDS)),
                tuple(rng.uniform(0.05, 0.95, 2) * self.imgsz),
                float(np.exp(rng.uniform(np.log(6), np.log(80)))),
                float(rng.uniform(-0.5, 0.5)),
            )
            for _ in range(int(rng.integers(0, 4)))
        ]
        frame = render_frame(
            scene, centers, spans, depths, rng, lookalikes=looks, blur_px=float(rng.choice([0, 0, 0.7]))
        )
        keep = (frame.visible_fraction > 0.4) & np.all(np.isfinite(frame.boxes_xyxy_px), axis=1)
        return frame.image, frame.boxes_xyxy_px[keep]


def augment(
    image: np.ndarray,
    boxes: np.ndarray,
    imgsz: int,
    rng: np.random.Generator,
    sky: np.ndarray | None,
    *,
    rescale: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Letterbox to ``imgsz`` at a random scale and place (small far drones), flip, colour, blur, noise."""
    boxed, lb = letterbox(image, (imgsz, imgsz))
    b = np.concatenate([lb.to_input(boxes[:, :2]), lb.to_input(boxes[:, 2:])], axis=1) if len(boxes) else boxes
    scale = float(np.exp(rng.uniform(np.log(0.15), 0.0))) if rescale and rng.random() < 0.6 else 1.0
    if scale < 1.0:
        small = cv2.resize(boxed, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        canvas = sky.copy() if sky is not None else np.full_like(boxed, 114)
        ox, oy = (int(rng.integers(0, imgsz - small.shape[1] + 1)), int(rng.integers(0, imgsz - small.shape[0] + 1)))
        canvas[oy : oy + small.shape[0], ox : ox + small.shape[1]] = small
        boxed, b = canvas, b * scale + (ox, oy, ox, oy)
    if rng.random() < 0.5:
        boxed = boxed[:, ::-1].copy()
        b = np.stack([imgsz - b[:, 2], b[:, 1], imgsz - b[:, 0], b[:, 3]], axis=1) if len(b) else b
    hsv = cv2.cvtColor(boxed, cv2.COLOR_BGR2HSV).astype(np.float32)
    hsv *= rng.uniform((0.95, 0.5, 0.6), (1.05, 1.5, 1.4))
    boxed = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)
    if rng.random() < 0.3:
        boxed = cv2.GaussianBlur(boxed, (0, 0), float(rng.uniform(0.5, 1.5)))
    if rng.random() < 0.5:
        boxed = np.clip(boxed + rng.normal(0, rng.uniform(1, 6), boxed.shape), 0, 255).astype(np.uint8)
    keep = (b[:, 2] - b[:, 0] >= 2) & (b[:, 3] - b[:, 1] >= 2) if len(b) else np.zeros(0, bool)
    return boxed, b[keep]


def make_batch(items: list[tuple[np.ndarray, np.ndarray]]) -> tuple[torch.Tensor, list[torch.Tensor]]:
    imgs = np.stack([im[..., ::-1].transpose(2, 0, 1) for im, _ in items]).astype(np.float32) / 255.0
    return torch.from_numpy(imgs), [torch.from_numpy(np.asarray(b, np.float32).reshape(-1, 4)) for _, b in items]


# --------------------------------------------------------------------------------------------- model
def conv(c_in: int, c_out: int, k: int = 3, s: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, k, s, k // 2, bias=False), nn.BatchNorm2d(c_out), nn.SiLU(inplace=True))


class Block(nn.Module):
    """Residual pair of 3x3 convolutions."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.a, self.b = conv(c, c), conv(c, c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.b(self.a(x))


@dataclass(frozen=True)
class ModelConfig:
    widths: tuple[int, ...] = (16, 32, 64, 96, 128)  # stem, /4, /8, /16, /32

    @staticmethod
    def tiny() -> ModelConfig:
        return ModelConfig((8, 16, 16, 24, 32))


class DroneNet(nn.Module):
    """Backbone /2../32, top-down neck, heads at strides 8/16/32 giving (l, t, r, b, score) per cell."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        w0, w1, w2, w3, w4 = cfg.widths
        # no residual block at stride 4: at 640 px input it alone would cost ~0.5 GMAC of the
        # ~2 GMAC budget that keeps a 1920x1080 frame under 50 ms on two cores
        self.stem = nn.Sequential(conv(3, w0, 3, 2), conv(w0, w1, 3, 2))
        self.c3 = nn.Sequential(conv(w1, w2, 3, 2), Block(w2))
        self.c4 = nn.Sequential(conv(w2, w3, 3, 2), Block(w3))
        self.c5 = nn.Sequential(conv(w3, w4, 3, 2), Block(w4))
        self.lat4, self.lat3 = conv(w4 + w3, w3, 1), conv(w3 + w2, w2, 1)
        self.heads = nn.ModuleList(nn.Sequential(conv(c, c), nn.Conv2d(c, 5, 1)) for c in (w2, w3, w4))
        for h in self.heads:  # start with a low score everywhere (RetinaNet's prior)
            nn.init.constant_(h[-1].bias[4], -4.6)

    def raw(self, x: torch.Tensor) -> list[torch.Tensor]:
        p3 = self.c3(self.stem(x))
        p4 = self.c4(p3)
        p5 = self.c5(p4)
        n4 = self.lat4(torch.cat([F.interpolate(p5, scale_factor=2.0, mode="nearest"), p4], 1))
        n3 = self.lat3(torch.cat([F.interpolate(n4, scale_factor=2.0, mode="nearest"), p3], 1))
        return [h(f) for h, f in zip(self.heads, (n3, n4, p5))]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] RGB -> (B, 5, N): cx, cy, w, h (input px), drone score."""
        outs = []
        for raw, stride in zip(self.raw(x), STRIDES):
            boxes, logit = decode_level(raw, stride)
            outs.append(torch.cat([boxes, torch.sigmoid(logit)], 1))
        return torch.cat(outs, 2)


def cell_centres(h: int, w: int, stride: int, device: torch.device | None = None) -> torch.Tensor:
    """(2, h * w) cell centres in input pixels, row-major, on ``device`` (None: CPU)."""
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=torch.float32, device=device),
        torch.arange(w, dtype=torch.float32, device=device),
        indexing="ij",
    )
    return torch.stack([xs.reshape(-1), ys.reshape(-1)]) * stride + stride / 2


def decode_level(raw: torch.Tensor, stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 5, h, w) -> cxcywh (B, 4, h*w) input px and score logits (B, 1, h*w)."""
    b, _, h, w = raw.shape
    r = raw.reshape(b, 5, h * w)
    ltrb = F.softplus(r[:, :4]) * stride
    c = cell_centres(h, w, stride, raw.device)[None]
    x1, y1 = c[:, 0:1] - ltrb[:, 0:1], c[:, 1:2] - ltrb[:, 1:2]
    x2, y2 = c[:, 0:1] + ltrb[:, 2:3], c[:, 1:2] + ltrb[:, 3:4]
    return torch.cat([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1], 1), r[:, 4:5]


# ---------------------------------------------------------------------------------------------- loss
def assign(gt: torch.Tensor, centres: torch.Tensor, stride: int, size_range: tuple[float, float]) -> torch.Tensor:
    """(P,) index of the GT each cell predicts (-1: background): cells within 1.5 strides of a GT's
    centre, on the head whose size range holds the GT; the smallest GT wins ties."""
    out = torch.full((centres.shape[1],), -1, dtype=torch.long, device=centres.device)
    if gt.shape[0] == 0:
        return out
    side = torch.maximum(gt[:, 2] - gt[:, 0], gt[:, 3] - gt[:, 1])
    ok = (side >= size_range[0]) & (side < size_range[1])
    gc = (gt[:, :2] + gt[:, 2:]) / 2
    near = (torch.abs(centres[0][None] - gc[:, 0:1]) < 1.5 * stride) & (
        torch.abs(centres[1][None] - gc[:, 1:2]) < 1.5 * stride
    )
    near &= ok[:, None]
    area = ((gt[:, 2] - gt[:, 0]) * (gt[:, 3] - gt[:, 1]))[:, None].expand_as(near)
    cost = torch.where(near, area, torch.full_like(area, float("inf")))
    best, idx = cost.min(0)
    out[torch.isfinite(best)] = idx[torch.isfinite(best)]
    return out


def giou_loss(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """1 - GIoU of xyxy boxes (P, 4)."""
    iw = (torch.minimum(a[:, 2], b[:, 2]) - torch.maximum(a[:, 0], b[:, 0])).clamp(min=0)
    ih = (torch.minimum(a[:, 3], b[:, 3]) - torch.maximum(a[:, 1], b[:, 1])).clamp(min=0)
    inter = iw * ih
    union = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter
    hull = (torch.maximum(a[:, 2], b[:, 2]) - torch.minimum(a[:, 0], b[:, 0])) * (
        torch.maximum(a[:, 3], b[:, 3]) - torch.minimum(a[:, 1], b[:, 1])
    )
    iou = inter / union.clamp(min=1e-6)
    return 1 - (iou - (hull - union) / hull.clamp(min=1e-6))


def loss_fn(model: DroneNet, images: torch.Tensor, targets: list[torch.Tensor]) -> tuple[torch.Tensor, dict]:
    cls_terms, box_terms, n_pos = [], [], 0
    for raw, stride, rng_ in zip(model.raw(images), STRIDES, SIZE_RANGES):
        boxes, logit = decode_level(raw, stride)
        centres = cell_centres(raw.shape[2], raw.shape[3], stride, raw.device)
        for i, gt in enumerate(targets):
            idx = assign(gt, centres, stride, rng_)
            pos = idx >= 0
            target = pos.float()
            cls_terms.append(F.binary_cross_entropy_with_logits(logit[i, 0], target, reduction="sum"))
            if pos.any():
                b = boxes[i][:, pos].T
                pred = torch.cat([b[:, :2] - b[:, 2:] / 2, b[:, :2] + b[:, 2:] / 2], 1)
                box_terms.append(giou_loss(pred, gt[idx[pos]]).sum())
                n_pos += int(pos.sum())
    norm = max(n_pos, 1)
    cls = torch.stack(cls_terms).sum() / norm
    box = torch.stack(box_terms).sum() / norm if box_terms else images.sum() * 0
    return cls + 2.0 * box, {"cls": round(float(cls.detach()), 4), "box": round(float(box.detach()), 4), "pos": n_pos}


# ------------------------------------------------------------------------------------- train / eval
def collage(photos: list[Path], imgsz: int, rng: np.random.Generator, sky: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2-4 drone-net photos shrunk to 10-45 % of the input and pasted on a rendered sky: several
    small, off-centre drones per sample (drone-net alone has one large drone in the middle)."""
    canvas, out = sky.copy(), []
    for _ in range(int(rng.integers(2, 5))):
        image, boxes = load_photo(photos[int(rng.integers(len(photos)))])
        scale = float(rng.uniform(0.10, 0.45)) * imgsz / max(image.shape[:2])
        small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        h, w = small.shape[:2]
        ox, oy = int(rng.integers(0, imgsz - w + 1)), int(rng.integers(0, imgsz - h + 1))
        canvas[oy : oy + h, ox : ox + w] = small
        b = boxes * scale + (ox, oy, ox, oy)
        if out:  # boxes the new photo covers are gone
            prev = np.concatenate(out)
            hidden = (prev[:, 0] >= ox) & (prev[:, 1] >= oy) & (prev[:, 2] <= ox + w) & (prev[:, 3] <= oy + h)
            out = [prev[~hidden]]
        out.append(b)
    boxes = np.concatenate(out) if out else np.zeros((0, 4))
    return augment(canvas, boxes, imgsz, rng, None, rescale=False)


def real_crop(
    image: np.ndarray, boxes: np.ndarray, imgsz: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """An ``imgsz`` square of a real frame at full resolution (small far drones stay small), centred
    near a random drone half of the time; boxes less than 60 % inside are dropped."""
    h, w = image.shape[:2]
    if max(h, w) > imgsz:
        if len(boxes) and rng.random() < 0.5:
            b = boxes[int(rng.integers(len(boxes)))]
            c = (b[:2] + b[2:]) / 2 + rng.uniform(-0.4, 0.4, 2) * imgsz
        else:
            c = rng.uniform((0, 0), (w, h))
        x0 = int(np.clip(c[0] - imgsz / 2, 0, max(w - imgsz, 0)))
        y0 = int(np.clip(c[1] - imgsz / 2, 0, max(h - imgsz, 0)))
        image = image[y0 : y0 + imgsz, x0 : x0 + imgsz]
        if len(boxes):
            b = boxes - (x0, y0, x0, y0)
            clipped = np.clip(b, 0, (image.shape[1], image.shape[0], image.shape[1], image.shape[0]))
            area = np.prod(np.maximum(b[:, 2:] - b[:, :2], 1e-6), axis=1)
            inside = np.prod(np.maximum(clipped[:, 2:] - clipped[:, :2], 0), axis=1) / area
            boxes = clipped[inside >= 0.6]
    return augment(image, boxes, imgsz, rng, None, rescale=False)


def paste_negatives(image: np.ndarray, boxes: np.ndarray, patches: list[Path], rng: np.random.Generator) -> np.ndarray:
    """1-3 hard-negative patches pasted (unlabelled) where they cover no drone box."""
    out = image.copy()
    for _ in range(int(rng.integers(1, 4))):
        patch = cv2.imread(str(patches[int(rng.integers(len(patches)))]), cv2.IMREAD_COLOR)
        if patch is None or patch.shape[0] >= out.shape[0] or patch.shape[1] >= out.shape[1]:
            continue
        ph, pw = patch.shape[:2]
        x, y = int(rng.integers(0, out.shape[1] - pw)), int(rng.integers(0, out.shape[0] - ph))
        if len(boxes) and np.any(
            (boxes[:, 0] < x + pw) & (boxes[:, 2] > x) & (boxes[:, 1] < y + ph) & (boxes[:, 3] > y)
        ):
            continue
        out[y : y + ph, x : x + pw] = patch
    return out


def sample_item(
    photos: list[Path],
    synth: Synth,
    args: argparse.Namespace,
    rng: np.random.Generator,
    real: list[Path] | None = None,
    negatives: list[Path] | None = None,
) -> tuple:
    image, boxes = _sample(photos, synth, args, rng, real or [])
    if negatives and rng.random() < args.neg_frac:
        image = paste_negatives(image, boxes, negatives, rng)
    return image, boxes


def _sample(
    photos: list[Path], synth: Synth, args: argparse.Namespace, rng: np.random.Generator, real: list[Path]
) -> tuple:
    if real and rng.random() < args.real_frac:
        image, boxes = load_frame(real[int(rng.integers(len(real)))])
        return real_crop(image, boxes, args.imgsz, rng)
    if not photos or rng.random() < args.synthetic_frac:
        return synth.sample()
    sky = synth.scenes[int(rng.integers(len(synth.scenes)))].sky.astype(np.uint8)
    if rng.random() < args.collage_frac:
        return collage(photos, args.imgsz, rng, sky)
    image, boxes = load_photo(photos[int(rng.integers(len(photos)))])
    return augment(image, boxes, args.imgsz, rng, sky)


class Ema:
    """Exponential moving average of the weights (what gets exported): smoother than the last step."""

    def __init__(self, model: nn.Module, decay: float = 0.999) -> None:
        self.decay, self.state = decay, {k: v.detach().clone() for k, v in model.state_dict().items()}

    def update(self, model: nn.Module, step: int) -> None:
        d = self.decay * (1 - math.exp(-step / 500))  # ramp up: early weights are forgotten fast
        with torch.no_grad():
            for k, v in model.state_dict().items():
                if v.dtype.is_floating_point:
                    self.state[k].mul_(d).add_(v.detach(), alpha=1 - d)
                else:
                    self.state[k].copy_(v)


def save_checkpoint(
    path: Path,
    model: nn.Module,
    ema: Ema,
    opt: torch.optim.Optimizer,
    epoch: int,
    rng: np.random.Generator,
    args,
    devices: list[str],
) -> None:
    """Everything a resumed run needs, and ``devices``: the hardware every part of the run used (model card)."""
    tmp = path.with_suffix(".tmp")
    torch.save(
        {
            "model": model.state_dict(),
            "ema": ema.state,
            "opt": opt.state_dict(),
            "epoch": epoch,
            "rng": rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "args": vars(args),
            "devices": devices,
        },
        tmp,
    )
    tmp.replace(path)


def new_model(args: argparse.Namespace) -> DroneNet:
    return DroneNet(ModelConfig.tiny() if args.tiny else ModelConfig())


def resolve_device(name: str) -> torch.device:
    """``auto``: the first CUDA GPU when torch sees one, else the CPU; ``cuda`` without one is an error."""
    if name not in ("auto", "cpu", "cuda"):
        raise SystemExit(f"--device must be auto, cpu or cuda, got {name!r}")
    if name == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: this torch sees no CUDA GPU (a CPU build, or no driver); use --device cpu")
    return torch.device("cuda" if name == "cuda" or (name == "auto" and torch.cuda.is_available()) else "cpu")


def device_label(device: torch.device) -> str:
    """What the model card says the run used: ``CPU`` or ``GPU (<card name>)``."""
    return f"GPU ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else "CPU"


def train(args: argparse.Namespace) -> Path:
    """Train (or resume from ``<out>/last.pt``) and return the checkpoint; the EMA weights are what count.
    On a GPU the batches are drawn on the CPU as before (same random draws) and only the network runs on it."""
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    print(f"training on {device_label(device)}", flush=True)
    rng = np.random.default_rng(args.seed)
    splits = list_drone_net(Path(args.drone_net), args.seed)
    photos = splits["train"][: args.max_images] if args.max_images else splits["train"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = new_model(args).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=5e-4)
    ema = Ema(model)
    start = 0
    devices: list[str] = []
    ckpt = out / "last.pt"
    # the sky pool first: a resumed run draws the same skies, then takes the generator's saved state,
    # so an interrupted and resumed run trains exactly like an uninterrupted one (on the CPU)
    synth = Synth(args.imgsz, rng, pool=args.sky_pool)
    if args.resume and ckpt.is_file():
        state = torch.load(ckpt, map_location=device, weights_only=False)  # a run may resume on other hardware
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        ema.state = state["ema"]
        start = state["epoch"] + 1
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"].cpu())
        devices = list(state.get("devices", ["CPU"]))  # checkpoints before --device were all CPU runs
        print(f"resumed from {ckpt} at epoch {start}", flush=True)
    if device_label(device) not in devices:
        devices.append(device_label(device))
    real = (
        [f for clip in list_clips(Path(args.real), args.real_seed)["train"] for f in clip.frames] if args.real else []
    )
    negatives = sorted(Path(args.negatives).glob("*.png")) if args.negatives else []
    if args.real or args.negatives:
        print(f"real training frames: {len(real)}; hard-negative patches: {len(negatives)}", flush=True)
    total_steps = args.epochs * args.steps_per_epoch
    t0 = time.perf_counter()
    for epoch in range(start, args.epochs):
        model.train()
        for step in range(args.steps_per_epoch):
            k = epoch * args.steps_per_epoch + step
            for g in opt.param_groups:  # cosine decay with a short warm-up
                g["lr"] = args.lr * min(1.0, (k + 1) / 100) * 0.5 * (1 + math.cos(math.pi * k / max(total_steps, 1)))
            images, targets = make_batch(
                [sample_item(photos, synth, args, rng, real, negatives) for _ in range(args.batch)]
            )
            loss, parts = loss_fn(model, images.to(device), [t.to(device) for t in targets])
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            ema.update(model, k + 1)
            if step % args.log_every == 0:
                print(
                    f"epoch {epoch} step {step} loss {float(loss.detach()):.3f} {parts} {time.perf_counter() - t0:.0f}s",
                    flush=True,
                )
        save_checkpoint(ckpt, model, ema, opt, epoch, rng, args, devices)
        if args.val_every and ((epoch + 1) % args.val_every == 0 or epoch + 1 == args.epochs):
            onnx_path = export_onnx(ckpt, out / "val.onnx", args, "validation")
            det = OnnxYoloDetector(onnx_path, conf=0.001, imgsz=args.eval_imgsz or args.imgsz, threads=args.threads)
            val_map = drone_net_map(det, splits["val"])
            line = {"epoch": epoch, "val_map50": round(val_map, 4), "seconds": round(time.perf_counter() - t0)}
            with open(out / "val.jsonl", "a") as f:
                f.write(json.dumps(line) + "\n")
            print(line, flush=True)
    return ckpt


def export_onnx(ckpt: Path, path: Path, args: argparse.Namespace, command: str) -> Path:
    """Export the EMA weights; batch, height and width are dynamic (any multiple of 32)."""
    import onnx

    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    model = new_model(args)
    model.load_state_dict(state.get("ema", state["model"]))
    model.eval()
    path.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, 3, args.imgsz, args.imgsz)
    tmp = path.with_name(path.name + ".tmp")
    torch.onnx.export(
        model,
        dummy,
        str(tmp),
        input_names=["images"],
        output_names=["output0"],
        opset_version=17,
        dynamic_axes={"images": {0: "batch", 2: "height", 3: "width"}, "output0": {0: "batch", 2: "anchors"}},
        dynamo=False,
    )
    m = onnx.load(str(tmp))
    meta = {
        "names": "{0: 'drone'}",
        "swarmtrack_layout": "yolov8",
        "imgsz": str([args.imgsz, args.imgsz]),
        "stride": "32",
        "task": "detect",
        "training_command": command,
        "epochs": str(state["epoch"] + 1),
    }
    onnx.helper.set_model_props(m, meta)
    onnx.save(m, str(tmp))
    tmp.replace(path)
    size_mb = path.stat().st_size / 2**20
    if size_mb > 10:
        raise SystemExit(f"{path}: {size_mb:.1f} MB exceeds the 10 MB budget")
    return path


def drone_net_map(det: OnnxYoloDetector, images: list[Path]) -> float:
    dets, truths = [], []
    for p in images:
        image, boxes = load_photo(p)
        dets.append(det.detect([image])[0])
        truths.append(boxes)
    return average_precision(dets, truths)


def evaluate(onnx_path: Path, args: argparse.Namespace) -> dict:
    """mAP@0.5 on the drone-net test split, and recall/precision on fresh rendered scenes (drones >= 10 px)."""
    det = OnnxYoloDetector(onnx_path, conf=0.001, imgsz=args.eval_imgsz or args.imgsz, threads=args.threads)
    test = list_drone_net(Path(args.drone_net), args.seed)["test"][: args.max_test or None]
    plain = OnnxYoloDetector(
        onnx_path, conf=0.001, imgsz=args.eval_imgsz or args.imgsz, threads=args.threads, suppress_centred_inside=False
    )
    result = {
        "drone_net_test_images": len(test),
        "drone_net_test_map50": drone_net_map(det, test),
        "drone_net_test_map50_plain_nms": drone_net_map(plain, test),
    }
    rng = np.random.default_rng(args.seed + 1000)  # scenes the model never saw
    synth, counts = Synth(args.imgsz, rng, pool=4), MatchCounts()
    confident = OnnxYoloDetector(onnx_path, conf=0.25, imgsz=args.imgsz, threads=args.threads)
    for _ in range(args.synthetic_eval):
        image, gt = synth.sample()
        counted = np.maximum(gt[:, 2] - gt[:, 0], gt[:, 3] - gt[:, 1]) >= 10  # smaller drones are don't-care
        counts.add(confident.detect([image])[0].boxes_xyxy_px, gt, counted)
    result.update(
        rendered_frames=args.synthetic_eval, rendered_recall=counts.recall, rendered_precision=counts.precision
    )
    return result


CARD = """# swarmtrack drone detector — model card

- File: `{model}` ({size_mb:.2f} MB), ONNX opset 17, input `images` [B, 3, H, W] RGB in [0, 1], H and W
  dynamic multiples of 32 (trained at {imgsz} x {imgsz}; letterboxed with `detection.postprocess.letterbox`),
  output `output0` [B, 5, N] (YOLOv8 layout: cx, cy, w, h in input pixels, drone score). One class: `drone`.
- Architecture: anchor-free, heads at strides 8/16/32, {params} parameters (`training/train_detector.py`,
  `{width}` widths); the exported weights are the exponential moving average of training.
- Trained: {date}, {epochs} epochs x {steps} steps x batch {batch}, seed {seed}, on {devices}.

## Data
- drone-net (github.com/chuanenlin/drone-net, 2,664 labelled photos; not redistributed here): fixed split by
  SHA-256 of `"{seed}:<file name>"`: 15 % test (never seen in training), 5 % val, 80 % train
  ({n_train} train images used).
- Rendered sky scenes (`detection.render`): {synthetic_frac:.0%} of samples; 0-8 drones of 4-70 px, birds,
  planes and helicopters as unlabelled negatives, clouds, sun glare, tree lines, noise.
- Augmentation: random scale 0.15-1 pasted on rendered sky, collages of 2-4 shrunk photos on sky, flips,
  HSV gain, blur, noise.
- Real video: {real_line}

## Exact command
```
{command}
```

## Results of the training run
| what | value | target |
|---|---|---|
| drone-net test split mAP@0.5 ({drone_net_test_images} images, the shipped detector's NMS) | {drone_net_test_map50:.3f} | >= 0.80 |
| the same with plain NMS (no suppression of boxes centred inside others) | {drone_net_test_map50_plain_nms:.3f} | |
| rendered {imgsz}-px training-style scenes, drones >= 10 px: recall ({rendered_frames} frames) | {rendered_recall:.3f} | |
| the same: precision | {rendered_precision:.3f} | |

The last two rows are an internal check on scenes drawn like the training data, at {imgsz} px: their
clouds are drawn at the scale of the image, so small faint cloud puffs look like hazy far drones and
make most of the false alarms. The issue's figures on full-resolution rendered flights (swarm-50,
recall/precision for drones >= 10 px, images -> tracks MOTA, look-alikes, speed) come from
`python benchmarks/bench_detect.py --drone-net DIR --rendered` and are listed below when measured.

## Limits
Trained on photos of DJI-like quadcopters and rendered sprites; fixed-wing drones, night, and
drones below ~8 px at the network input are out of scope (use `--detector blob` for the latter).
"""


def write_card(
    path: Path, onnx_path: Path, metrics: dict, args: argparse.Namespace, command: str, n_train: int, devices: list[str]
) -> None:
    model = new_model(args)
    real_line = "none (drone-net photos and rendered scenes only)."
    if args.real:
        n_real = sum(len(c.frames) for c in list_clips(Path(args.real), args.real_seed)["train"])
        real_line = (
            f"{n_real} frames of the training clips of `{args.real}` (split by clip, seed {args.real_seed}; "
            f"{args.real_frac:.0%} of samples; licences in each clip's source.txt)"
        )
    if args.negatives:
        real_line += (
            f"; hard negatives: {len(list(Path(args.negatives).glob('*.png')))} patches from `{args.negatives}`"
        )
    text = CARD.format(
        model=onnx_path.as_posix(),
        size_mb=onnx_path.stat().st_size / 2**20,
        imgsz=args.imgsz,
        params=sum(p.numel() for p in model.parameters()),
        width="tiny" if args.tiny else "default",
        date=time.strftime("%Y-%m-%d"),
        epochs=args.epochs,
        steps=args.steps_per_epoch,
        batch=args.batch,
        seed=args.seed,
        n_train=n_train,
        synthetic_frac=args.synthetic_frac,
        command=command,
        real_line=real_line,
        devices=" and ".join(devices) or "CPU",
        **metrics,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--drone-net", required=True, help="the drone-net folder (images/ + normalized-labels/ or labels/)")
    p.add_argument("--out", default="runs/drone", help="checkpoints and metrics go here")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--steps-per-epoch", type=int, default=200)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--imgsz", type=int, default=640)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="auto", help="auto (default: a CUDA GPU when torch sees one), cpu or cuda")
    p.add_argument("--synthetic-frac", type=float, default=0.35, help="share of rendered sky samples")
    p.add_argument("--collage-frac", type=float, default=0.3, help="share of photo samples made of 2-4 shrunk photos")
    p.add_argument("--val-every", type=int, default=5, help="val-split mAP every N epochs (0: never)")
    p.add_argument("--eval-imgsz", type=int, default=0, help="input size for drone-net val/test (0: --imgsz)")
    p.add_argument("--sky-pool", type=int, default=12, help="rendered skies reused across samples")
    p.add_argument("--max-images", type=int, default=0, help="use only the first N training photos (smoke tests)")
    p.add_argument("--max-test", type=int, default=0, help="evaluate on only N test photos (smoke tests; 0 = all)")
    p.add_argument("--synthetic-eval", type=int, default=100, help="rendered frames for recall/precision")
    p.add_argument("--real", default="", help="real labelled clips (detection.clips layout): train clips are sampled")
    p.add_argument("--real-seed", type=int, default=0, help="seed of the split by clip")
    p.add_argument("--real-frac", type=float, default=0.4, help="share of samples from real training clips")
    p.add_argument("--negatives", default="", help="hard-negative patches (real_data.py mine) pasted unlabelled")
    p.add_argument("--neg-frac", type=float, default=0.3, help="share of samples that get hard negatives pasted in")
    p.add_argument("--tiny", action="store_true", help="a very small model (smoke tests)")
    p.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    p.add_argument("--log-every", type=int, default=20)
    p.add_argument("--export", default="", help="write the ONNX model here (default <out>/drone_detector.onnx)")
    p.add_argument("--card", default="", help="write the model card here (default <out>/model_card.md)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    command = "python training/train_detector.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    ckpt = train(args)
    out = Path(args.out)
    onnx_path = export_onnx(ckpt, Path(args.export) if args.export else out / "drone_detector.onnx", args, command)
    metrics = evaluate(onnx_path, args)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    print(json.dumps(metrics, indent=2))
    n_train = len(list_drone_net(Path(args.drone_net), args.seed)["train"][: args.max_images or None])
    devices = torch.load(ckpt, map_location="cpu", weights_only=False).get("devices", ["CPU"])
    write_card(
        Path(args.card) if args.card else out / "model_card.md", onnx_path, metrics, args, command, n_train, devices
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
