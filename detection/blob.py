"""A classical detector for small drones against sky: morphology, threshold, components.

For a drone a few pixels across, a CNN at 640 px input sees little more than a dot;
the sky around it, though, is smooth. A morphological closing (for dark drones) or
opening (for bright ones) with a structuring element larger than the drone estimates
the local sky without it, so the black-hat ``closing - image`` (top-hat
``image - opening``) is a local background subtraction that leaves only compact
features smaller than the element. Thresholding that response at a multiple of its
robust noise level and grouping pixels into connected components gives the blobs;
size and aspect filters drop specks, cloud edges and wires. Cloud texture is the
remaining trap: the gaps between bright cloud puffs are "dark compact features" too. So
a blob must also stand out from the texture of its own background: its peak must exceed
``texture_sigma`` times the local standard deviation of the background estimate (the
closing or opening itself, over a window twice the element's size), which is near zero on
clear sky and large inside broken cloud.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from detection.errors import DetectionError
from detection.types import Detections2D

POLARITIES = ("dark", "bright", "both")


@dataclass(frozen=True)
class BlobConfig:
    """Settings of ``BlobDetector``.

    Attributes
    ----------
    polarity : "dark" (drone darker than the sky, the usual case), "bright" or "both".
    kernel_px : side of the square structuring element; blobs larger than about this
        are taken for background. Odd, >= 3.
    threshold_sigma : a component's peak response must exceed this many sensor-noise
        sigmas (estimated from the image, see ``response_threshold``).
    min_contrast : floor of that threshold, grey levels (0-255).
    min_area_px, max_area_px : pixel count of a component (at half the threshold).
    max_aspect : longest over shortest side of its box.
    max_detections : at most this many per image, the strongest first.
    texture_sigma : a blob's peak must exceed this many local standard deviations of the
        background estimate around it (0 turns the test off).
    """

    polarity: str = "dark"
    kernel_px: int = 31
    threshold_sigma: float = 5.0
    min_contrast: float = 10.0
    min_area_px: int = 2
    max_area_px: int = 4000
    max_aspect: float = 4.0
    max_detections: int = 200
    texture_sigma: float = 3.0

    def __post_init__(self) -> None:
        if self.polarity not in POLARITIES:
            raise DetectionError(f"polarity must be one of {', '.join(POLARITIES)}, got {self.polarity!r}")
        if not isinstance(self.kernel_px, int) or self.kernel_px < 3 or self.kernel_px % 2 == 0:
            raise DetectionError(f"kernel_px must be an odd integer >= 3, got {self.kernel_px!r}")
        for name in ("threshold_sigma", "min_contrast", "max_aspect"):
            if not float(getattr(self, name)) > 0:
                raise DetectionError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 1 <= self.min_area_px <= self.max_area_px:
            raise DetectionError(f"need 1 <= min_area_px <= max_area_px, got {self.min_area_px} and {self.max_area_px}")
        if not float(self.texture_sigma) >= 0:
            raise DetectionError(f"texture_sigma must be >= 0, got {self.texture_sigma!r}")
        if self.max_detections < 1:
            raise DetectionError(f"max_detections must be >= 1, got {self.max_detections}")


def _response_and_background(gray: np.ndarray, config: BlobConfig) -> tuple[np.ndarray, np.ndarray]:
    """The response and the background estimate (closing for dark, opening for bright; float32)."""
    # Pad by replication: it keeps a sky gradient monotone up to the edge, and closing or
    # opening leaves monotone ramps unchanged, so the border gives no false response.
    # (morphologyEx's own borderType does not do this; its borders act as constants.)
    r = config.kernel_px // 2
    smooth = cv2.copyMakeBorder(cv2.GaussianBlur(gray, (3, 3), 0), r, r, r, r, cv2.BORDER_REPLICATE)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (config.kernel_px, config.kernel_px))
    out = np.zeros(smooth.shape, np.float32)
    background = None
    base = smooth.astype(np.float32)
    if config.polarity in ("dark", "both"):
        closed = cv2.morphologyEx(smooth, cv2.MORPH_CLOSE, kernel)
        out = np.maximum(out, closed.astype(np.float32) - base)  # = black-hat
        background = closed
    if config.polarity in ("bright", "both"):
        opened = cv2.morphologyEx(smooth, cv2.MORPH_OPEN, kernel)
        out = np.maximum(out, base - opened.astype(np.float32))  # = top-hat
        background = opened if background is None else np.maximum(background, opened)
    if background is None:  # BlobConfig allows no other polarity
        raise DetectionError(f"polarity must be one of {', '.join(POLARITIES)}, got {config.polarity!r}")
    return out[r:-r, r:-r], background[r:-r, r:-r].astype(np.float32)


def background_texture(background: np.ndarray, window_px: int) -> np.ndarray:
    """(H, W) float32 local standard deviation of ``background`` over a ``window_px`` square."""
    m = cv2.boxFilter(background, -1, (window_px, window_px), borderType=cv2.BORDER_REPLICATE)
    m2 = cv2.boxFilter(background * background, -1, (window_px, window_px), borderType=cv2.BORDER_REPLICATE)
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def response_threshold(gray: np.ndarray, config: BlobConfig) -> float:
    """``max(min_contrast, threshold_sigma * noise sigma)``, grey levels.

    The sensor noise sigma is estimated from the image itself, robustly: the median
    absolute difference of horizontal neighbours (x 1.4826 / sqrt 2), on every third
    row. The hat response of pure noise is skewed (an extreme over the kernel minus a
    sample), so its own spread would understate its tail; the image noise does not.
    """
    rows = gray[::3].astype(np.float32)
    diff = np.abs(np.diff(rows, axis=1)).ravel()
    sigma = 1.4826 * float(np.median(diff)) / np.sqrt(2.0)
    return max(config.min_contrast, config.threshold_sigma * sigma)


def find_blobs(response: np.ndarray, threshold: float, config: BlobConfig) -> Detections2D:
    """Components of ``response > threshold / 2`` whose peak exceeds ``threshold``.

    Each box is centred on the response-weighted centroid (sub-pixel, continuous pixel
    coordinates) with the component's extent as its size. Score = peak / (peak + threshold).
    """
    mask = (response > threshold / 2).astype(np.uint8)
    n, label_image, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return Detections2D.empty()
    labels = np.asarray(label_image, np.int32)  # CV_32S already: no copy
    ys, xs = np.nonzero(labels)  # only labelled pixels: a few hundred, not the whole image
    lab = labels[ys, xs]
    w = response[ys, xs].astype(np.float64)
    mass = np.maximum(np.bincount(lab, weights=w, minlength=n), 1e-12)
    cx = np.bincount(lab, weights=w * (xs + 0.5), minlength=n) / mass
    cy = np.bincount(lab, weights=w * (ys + 0.5), minlength=n) / mass
    peak = np.zeros(n)
    np.maximum.at(peak, lab, w)
    bw, bh, area = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT], stats[:, cv2.CC_STAT_AREA]
    aspect = np.maximum(bw, bh) / np.maximum(np.minimum(bw, bh), 1)
    keep = (
        (peak > threshold) & (area >= config.min_area_px) & (area <= config.max_area_px) & (aspect <= config.max_aspect)
    )
    keep[0] = False
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(-peak[idx], kind="stable")][: config.max_detections]
    boxes = np.stack(
        [cx[idx] - bw[idx] / 2, cy[idx] - bh[idx] / 2, cx[idx] + bw[idx] / 2, cy[idx] + bh[idx] / 2], axis=1
    )
    return Detections2D(boxes, peak[idx] / (peak[idx] + threshold), np.zeros(idx.size, dtype=np.int64))


class BlobDetector:
    """Drones as compact dark (or bright) blobs against sky; no model. Same ``detect`` as the ONNX detector."""

    def __init__(self, config: BlobConfig | None = None) -> None:
        self.config = config or BlobConfig()

    def detect(self, images: Sequence[np.ndarray]) -> list[Detections2D]:
        """One ``Detections2D`` (raw pixels, class 0) per image; images (H, W, 3) BGR or (H, W) grey uint8."""
        out = []
        for k, image in enumerate(images):
            img = np.asarray(image)
            if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
                raise DetectionError(
                    f"image {k} must be (H, W, 3) uint8 BGR or (H, W) grey, got {img.shape} {img.dtype}"
                )
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
            response, background = _response_and_background(gray, self.config)
            threshold = response_threshold(gray, self.config)
            blobs = find_blobs(response, threshold, self.config)
            if self.config.texture_sigma > 0 and len(blobs):
                texture = background_texture(background, 2 * self.config.kernel_px + 1)
                h, w = gray.shape
                col = np.clip(blobs.centers_px[:, 0].astype(int), 0, w - 1)
                row = np.clip(blobs.centers_px[:, 1].astype(int), 0, h - 1)
                peak = blobs.scores * threshold / (1.0 - blobs.scores)  # score = peak / (peak + threshold)
                keep = peak > self.config.texture_sigma * texture[row, col]
                blobs = Detections2D(blobs.boxes_xyxy_px[keep], blobs.scores[keep], blobs.class_ids[keep])
            out.append(blobs)
        return out
