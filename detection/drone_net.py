"""The drone-net photo set (github.com/chuanenlin/drone-net) on disk: its layout, labels and fixed split.

Layout: ``images/*.jpg`` with YOLO labels ``normalized-labels/<stem>.txt`` (``class cx cy w h``
as fractions of the image) or ``labels/<stem>.txt`` (the same in pixels). The split is a
seeded SHA-256 of each file name, so it does not depend on listing order or machine:
15 % test (never trained on), 5 % validation, 80 % training.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from detection.errors import DetectionError

SPLITS = ("train", "val", "test")


def split_of(name: str, seed: int, test_frac: float = 0.15, val_frac: float = 0.05) -> str:
    """'test', 'val' or 'train' for one file name."""
    h = int.from_bytes(hashlib.sha256(f"{seed}:{name}".encode()).digest()[:8], "big") / 2**64
    return "test" if h < test_frac else "val" if h < test_frac + val_frac else "train"


def read_labels(folder: Path, stem: str, width: int, height: int) -> np.ndarray:
    """(M, 4) xyxy pixel boxes of one image; normalised labels preferred, pixel labels accepted."""
    for sub, normalised in (("normalized-labels", True), ("labels", False)):
        path = folder / sub / f"{stem}.txt"
        if path.is_file():
            rows = [r.split() for r in path.read_text().splitlines() if r.strip()]
            try:
                vals = np.array([[float(v) for v in r[1:5]] for r in rows if len(r) >= 5], np.float64).reshape(-1, 4)
            except ValueError:
                raise DetectionError(f"{path}: labels must be 'class cx cy w h' numbers") from None
            if normalised and np.all(vals <= 1.5):
                vals *= (width, height, width, height)
            cx, cy, w, h = vals.T
            return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    return np.zeros((0, 4))


def list_split(folder: Path, seed: int) -> dict[str, list[Path]]:
    """Images of each split, sorted by name."""
    images = sorted((folder / "images").glob("*.jpg")) + sorted((folder / "images").glob("*.png"))
    if not images:
        raise DetectionError(f"{folder}/images: no images (expected the drone-net layout images/ + normalized-labels/)")
    out: dict[str, list[Path]] = {s: [] for s in SPLITS}
    for p in images:
        out[split_of(p.name, seed)].append(p)
    return out


def load_photo(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) BGR image and its (M, 4) xyxy pixel boxes."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DetectionError(f"{path}: cannot read as an image")
    return image, read_labels(path.parent.parent, path.stem, image.shape[1], image.shape[0])
