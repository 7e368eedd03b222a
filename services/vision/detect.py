"""Finding the coloured markers in a colour image: HSV segmentation, morphology, contours, moments.

Pure functions: an image in, blobs out. Whether the blobs make a usable frame (one per marker, none
merged or cut) is judged by `judge_blobs`, against the area a marker should have at its distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import BaseModel, Field


class DetectorConfig(BaseModel):
    """Colour and shape of a marker blob. Hues are OpenCV's (0-179, i.e. degrees / 2)."""

    hue_ranges: list[tuple[int, int]] = Field(
        default=[(0, 8), (172, 179)], description="inclusive hue intervals of the marker colour (default red)")
    min_saturation: int = Field(110, ge=0, le=255, description="pixels less saturated than this are not marker")
    min_value: int = Field(60, ge=0, le=255, description="pixels darker than this are not marker")
    open_kernel_px: int = Field(3, ge=1, le=15, description="size of the opening that removes specks, px (1: none)")
    min_area_px: int = Field(4, ge=1, description="blobs smaller than this are noise, px")
    noise_area_ratio: float = Field(0.15, gt=0, lt=1, description="blobs under this fraction of a marker's expected area are noise")
    occluded_area_ratio: float = Field(0.6, gt=0, lt=1, description="a blob under this fraction of the expected area is a cut marker")
    merged_area_ratio: float = Field(1.6, gt=1, description="a blob over this multiple of the expected area is merged markers")
    min_solidity: float = Field(0.85, gt=0, le=1, description="area / convex-hull area; below it two markers touch")


@dataclass
class Blobs:
    """Connected marker-coloured regions of one image."""

    centroids: np.ndarray  # (k, 2) px, sub-pixel (first image moments of the blob mask)
    areas: np.ndarray  # (k,) px
    solidity: np.ndarray  # (k,) area / convex-hull area
    at_border: np.ndarray  # (k,) bool: the blob touches the image edge (partly out of view)
    boxes: np.ndarray  # (k, 4) int x, y, w, h
    masks: list[np.ndarray]  # k uint8 masks, each the size of its box

    def __len__(self) -> int:
        return len(self.areas)

    def select(self, keep: np.ndarray) -> "Blobs":
        idx = np.flatnonzero(keep)
        return Blobs(self.centroids[idx], self.areas[idx], self.solidity[idx], self.at_border[idx],
                     self.boxes[idx], [self.masks[i] for i in idx])


def marker_mask(bgr: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """uint8 mask (0/255) of the marker-coloured pixels, specks removed."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = None
    for lo, hi in cfg.hue_ranges:
        part = cv2.inRange(hsv, (lo, cfg.min_saturation, cfg.min_value), (hi, 255, 255))
        mask = part if mask is None else cv2.bitwise_or(mask, part)
    if cfg.open_kernel_px > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.open_kernel_px, cfg.open_kernel_px))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return mask


def blobs_in_mask(mask: np.ndarray, min_area_px: int = 1) -> Blobs:
    h, w = mask.shape
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cents, areas, solid, border, boxes, masks = [], [], [], [], [], []
    for c in contours:
        x, y, bw, bh = cv2.boundingRect(c)
        roi = np.zeros((bh, bw), np.uint8)
        cv2.drawContours(roi, [c], -1, 255, thickness=cv2.FILLED, offset=(-x, -y))
        roi &= mask[y:y + bh, x:x + bw]
        mom = cv2.moments(roi, binaryImage=True)
        if mom["m00"] < min_area_px:
            continue
        hull_area = cv2.contourArea(cv2.convexHull(c))
        # contour areas run through pixel centres: compare like with like
        solid.append(min(1.0, cv2.contourArea(c) / hull_area) if hull_area > 0 else 1.0)
        cents.append((x + mom["m10"] / mom["m00"], y + mom["m01"] / mom["m00"]))
        areas.append(mom["m00"])
        border.append(x == 0 or y == 0 or x + bw == w or y + bh == h)
        boxes.append((x, y, bw, bh))
        masks.append(roi)
    return Blobs(np.asarray(cents, float).reshape(-1, 2), np.asarray(areas, float), np.asarray(solid, float),
                 np.asarray(border, bool), np.asarray(boxes, int).reshape(-1, 4), masks)


def detect_blobs(bgr: np.ndarray, cfg: DetectorConfig) -> Blobs:
    """All marker-coloured blobs of a BGR image (uint8, h×w×3)."""
    return blobs_in_mask(marker_mask(bgr, cfg), cfg.min_area_px)


@dataclass
class Judgement:
    """Which blobs are markers, how much each can be trusted, and what (if anything) spoils the frame."""

    keep: np.ndarray  # (k_all,) bool: which of the blobs given are markers (the rest is noise)
    markers: Blobs
    confidence: np.ndarray  # (k,) in [0, 1]
    reason: str  # "" when every marker is whole and in view, one blob each
    ratio: np.ndarray  # (k,) area / a whole marker's expected area
    merged: np.ndarray  # (k,) bool: two or more markers in one blob
    cut: np.ndarray  # (k,) bool: part of the marker hidden or out of view


def judge_blobs(blobs: Blobs, expected_area_px: np.ndarray, m: int, cfg: DetectorConfig) -> Judgement:
    """Drop noise, then refuse the frame when a marker is cut, merged, out of view or missing.

    `expected_area_px` (k,): the area each blob would have as one whole marker at its distance.
    """
    ratio = blobs.areas / np.maximum(expected_area_px, 1e-9)
    keep = ratio >= cfg.noise_area_ratio
    markers = blobs.select(keep)
    ratio = ratio[keep]
    shape = np.minimum(1.0, markers.solidity / max(cfg.min_solidity, 1e-9))
    confidence = np.clip(np.minimum(np.minimum(ratio, 1 / np.maximum(ratio, 1e-9)), shape), 0.0, 1.0)

    def where(mask: np.ndarray) -> str:
        return ", ".join(f"({u:.0f}, {v:.0f}) px" for u, v in markers.centroids[mask][:3])

    reason = ""
    merged = (ratio > cfg.merged_area_ratio) | ((markers.solidity < cfg.min_solidity) & (ratio > cfg.occluded_area_ratio))
    cut = ratio < cfg.occluded_area_ratio
    if markers.at_border.any():
        reason = f"marker at the image border (partly out of view) at {where(markers.at_border)}"
    elif merged.any():
        reason = f"merged markers (blob {ratio[merged].max():.1f}x a marker's area) at {where(merged)}"
    elif cut.any():
        reason = f"partly occluded marker ({ratio[cut].min():.0%} of its area visible) at {where(cut)}"
    elif len(markers) < m:
        reason = f"missing marker: found {len(markers)} of {m}"
    elif len(markers) > m:
        reason = f"ambiguous: {len(markers)} marker-like blobs for {m} markers"
    return Judgement(keep, markers, confidence, reason, ratio, merged, (cut | markers.at_border) & ~merged)


def merged_count(ratio: np.ndarray) -> np.ndarray:
    """How many markers a merged blob of `ratio` × a marker's area stands for: at least 2 (overlapping
    markers hide part of each other, so the area undercounts them)."""
    return np.maximum(2, np.ceil(np.asarray(ratio, float) - 0.25)).astype(int)
