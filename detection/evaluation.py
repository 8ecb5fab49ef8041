"""Scoring 2D detections against labelled boxes: IoU, VOC average precision, recall/precision.

Boxes are ``(N, 4)`` xyxy in raw image pixels. Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from detection.types import Detections2D


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) intersection over union of xyxy boxes ``a`` (A, 4) and ``b`` (B, 4)."""
    a, b = np.asarray(a, np.float64).reshape(-1, 4), np.asarray(b, np.float64).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def average_precision(dets: Sequence[Detections2D], truths: Sequence[np.ndarray], iou_thr: float = 0.5) -> float:
    """VOC all-point AP of single-class detections over images: detections sorted by score
    claim the unclaimed truth box of highest IoU when it is ``>= iou_thr``. NaN without truth."""
    scores, hits = [], []
    n_gt = sum(len(t) for t in truths)
    for det, gt in zip(dets, truths):
        order = np.argsort(-det.scores, kind="stable")
        iou = iou_matrix(det.boxes_xyxy_px[order], gt)
        used = np.zeros(len(gt), bool)
        for k, i in enumerate(order):
            cand = np.where(used, -1.0, iou[k]) if len(gt) else np.zeros(0)
            j = int(np.argmax(cand)) if cand.size else -1
            hit = j >= 0 and cand[j] >= iou_thr
            if hit:
                used[j] = True
            scores.append(float(det.scores[i]))
            hits.append(hit)
    if n_gt == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores), kind="stable")
    tp = np.cumsum(np.asarray(hits, float)[order])
    recall, precision = tp / n_gt, tp / np.arange(1, len(tp) + 1)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[1.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    return float(np.sum((r[1:] - r[:-1]) * p[1:]))


@dataclass
class MatchCounts:
    """Running totals: ``tp`` detections on counted boxes, ``fp`` on nothing, ``fn`` counted boxes missed."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else float("nan")

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else float("nan")

    def add(self, det_boxes: np.ndarray, gt_boxes: np.ndarray, counted: np.ndarray, *, iou_thr: float = 0.3,
            dont_care_iou: float = 0.1) -> None:
        """Match one image's detections to its truth boxes one to one, highest IoU first.

        ``counted`` (G,) marks the boxes recall is measured on. A detection matched to an
        uncounted box (too small, mostly hidden), or unmatched but overlapping one by
        ``>= dont_care_iou``, is neither a hit nor a false alarm; every other unmatched
        detection (on sky, a look-alike, a duplicate) is a false alarm.
        """
        gt_boxes = np.asarray(gt_boxes, np.float64).reshape(-1, 4)
        counted = np.asarray(counted, bool).reshape(-1)
        iou = iou_matrix(det_boxes, gt_boxes)
        det_match = np.full(iou.shape[0], -1)
        used = np.zeros(iou.shape[1], bool)
        pairs = np.argwhere(iou >= iou_thr)
        for i, j in pairs[np.argsort(-iou[pairs[:, 0], pairs[:, 1]], kind="stable")]:
            if det_match[i] < 0 and not used[j]:
                det_match[i], used[j] = j, True
        self.tp += int(np.sum(counted[det_match[det_match >= 0]]))
        for i in np.flatnonzero(det_match < 0):
            if not np.any((iou[i] >= dont_care_iou) & ~counted):
                self.fp += 1
        self.fn += int(np.sum(counted & ~used))
