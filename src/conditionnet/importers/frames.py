"""Source frames in: image files and videos, read one frame at a time, and the one resize rule that fits
every frame to the image encoder's square input.

PIL and PyAV are imported inside the functions that use them, so planning an import loads neither.
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ImportInputError

#: Side length of the square frames the image encoder (DINOv2 ViT-S/14) takes.
ENCODER_SIZE = 224
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


# --------------------------------------------------------------------------------------------- resize rule


def fit_to_encoder(image: np.ndarray, size: int = ENCODER_SIZE) -> np.ndarray:
    """THE resize rule of every importer: scale the shorter side to `size` (bilinear, antialiased),
    then crop the centre `size`×`size` square. Aspect ratio is kept, nothing is padded; for a landscape
    frame the left and right edges are cut equally (an odd leftover pixel is cut on the right/bottom).
    Grey, RGBA and 16-bit frames become 8-bit RGB first.
    """
    arr = as_rgb8(image)
    if arr.shape[:2] == (size, size):
        return np.ascontiguousarray(arr)
    return _scale_and_crop(arr, size)


def as_rgb8(image: np.ndarray) -> np.ndarray:
    """An (H, W, 3) uint8 array from a grey, RGB, RGBA, 16-bit or float frame; ValueError for anything else."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        # 16-bit or float frames: scale to 0..255 by their dtype's range, not by the frame's own maximum,
        # so brightness stays comparable across frames.
        if np.issubdtype(arr.dtype, np.integer):
            arr = (arr.astype(np.float64) * 255.0 / np.iinfo(arr.dtype).max).round().astype(np.uint8)
        else:
            arr = (np.clip(arr, 0.0, 1.0) * 255.0).round().astype(np.uint8)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    elif arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[:, :, :3]
    elif arr.ndim == 3 and arr.shape[2] == 1:
        arr = np.repeat(arr, 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"frame of shape {np.asarray(image).shape} is not an image")
    return arr


def _scale_and_crop(arr: np.ndarray, size: int) -> np.ndarray:
    from PIL import Image

    h, w = arr.shape[:2]
    scale = size / min(h, w)
    new_w, new_h = max(size, round(w * scale)), max(size, round(h * scale))
    im = Image.fromarray(arr).resize((new_w, new_h), Image.BILINEAR)
    left, top = (new_w - size) // 2, (new_h - size) // 2
    return np.asarray(im.crop((left, top, left + size, top + size)))


# --------------------------------------------------------------------------------------------- image files


def read_image(path: Path) -> np.ndarray:
    """One image file as an array; an unreadable file is an ImportInputError naming it."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                return np.asarray(im)
            return np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise ImportInputError(
            path,
            f"unreadable image ({exc})",
            "re-export this frame as PNG or JPEG, or delete it and its timestamp file",
        ) from None


def natural_key(name: str) -> list:
    """Sort 'img_2' before 'img_10' (frame files are not always zero-padded)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def list_images(folder: Path) -> list[Path]:
    """The image files directly in `folder`, in natural name order (the frame order)."""
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=lambda p: natural_key(p.name),
    )


def iter_images(paths: Sequence[Path]) -> Iterator[np.ndarray]:
    for p in paths:
        yield read_image(p)


# --------------------------------------------------------------------------------------------- videos


def _open_container(source: Path | bytes, name: str):
    import av

    try:
        return av.open(io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else str(source))
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        raise ImportInputError(
            name, f"unreadable video ({exc})", "re-encode it as H.264 MP4 (e.g. `ffmpeg -i IN -c:v libx264 OUT.mp4`)"
        ) from None


def probe_video(source: Path | bytes, name: str) -> tuple[int, float | None]:
    """(frame count, frame rate) of a video; counts by demuxing packets (no decoding)."""
    import av

    with _open_container(source, name) as container:
        if not container.streams.video:
            raise ImportInputError(name, "has no video stream", "store the camera as an MP4 video stream")
        stream = container.streams.video[0]
        rate = float(stream.average_rate) if stream.average_rate else None
        try:
            count = sum(1 for packet in container.demux(stream) if packet.size > 0)
        except av.error.FFmpegError as exc:
            raise ImportInputError(name, f"corrupt video ({exc})", "re-encode it as H.264 MP4") from None
    return count, rate


def iter_video(source: Path | bytes, name: str, with_time: bool = False) -> Iterator[Any]:
    """Decode RGB frames one at a time (with their presentation time in seconds when asked)."""
    import av

    container = _open_container(source, name)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        base = float(stream.time_base) if stream.time_base else 0.0
        try:
            for frame in container.decode(stream):
                rgb = frame.to_ndarray(format="rgb24")
                if with_time:
                    yield (frame.pts * base if frame.pts is not None else None), rgb
                else:
                    yield rgb
        except av.error.FFmpegError as exc:
            raise ImportInputError(name, f"video cannot be decoded ({exc})", "re-encode it as H.264 MP4") from None
    finally:
        container.close()


def select_frames(frames: Iterator[np.ndarray], indices: Sequence[int], name: str) -> Iterator[np.ndarray]:
    """Stream the frames at non-decreasing `indices` (repeats allowed) out of a frame iterator."""
    it = iter(frames)
    pos, current = -1, None
    for want in indices:
        while pos < want:
            try:
                current = next(it)
            except StopIteration:
                raise ImportInputError(
                    name,
                    f"ends after {pos + 1} frames, but frame {want} is needed",
                    "the file is truncated: re-export it, or fix the frame count the metadata declares",
                ) from None
            pos += 1
        yield current
