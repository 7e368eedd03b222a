"""Where frames come from: the bus (CameraFrame messages), a local camera (device:N), or files (file:PATH:
one image, a folder or glob of images in name order, or a video)."""

from __future__ import annotations

import glob
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


@dataclass(frozen=True)
class SourceSpec:
    kind: str  # "bus" | "device" | "file"
    device: int | None = None
    path: str | None = None


def parse_source(spec: str) -> SourceSpec:
    """`bus`, `device:N` or `file:PATH`; ValueError with the accepted forms otherwise."""
    if spec == "bus":
        return SourceSpec("bus")
    kind, _, rest = spec.partition(":")
    if kind == "device" and rest.isdigit():
        return SourceSpec("device", device=int(rest))
    if kind == "file" and rest:
        return SourceSpec("file", path=rest)
    raise ValueError(f"unknown source {spec!r}: use bus, device:N (a camera index) or file:PATH")


def image_files(path: str) -> list[Path] | None:
    """The images `path` names (one image, a folder of images, a glob), or None when it is not images."""
    p = Path(path)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    elif any(ch in path for ch in "*?["):
        files = sorted(Path(f) for f in glob.glob(path) if Path(f).suffix.lower() in IMAGE_SUFFIXES)
    elif p.suffix.lower() in IMAGE_SUFFIXES:
        files = [p] if p.exists() else []
    else:
        return None
    return files


def local_frames(spec: SourceSpec) -> Iterator[np.ndarray]:
    """BGR images from a device or files, in order; raises ValueError when the source cannot be opened."""
    files = image_files(spec.path) if spec.kind == "file" else None
    if files is not None:
        if not files:
            raise ValueError(f"no images at {spec.path}")
        for f in files:
            img = cv2.imread(str(f), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError(f"{f} is not a readable image")
            yield img
        return
    cap = cv2.VideoCapture(spec.device if spec.kind == "device" else spec.path)
    if not cap.isOpened():
        raise ValueError(f"cannot open {'camera ' + str(spec.device) if spec.kind == 'device' else spec.path}")
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            yield img
    finally:
        cap.release()
