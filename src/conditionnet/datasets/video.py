"""Per-camera frame storage: H.264 MP4 through PyAV, or one PNG per frame (lossless)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

# Near-lossless: features are computed from decoded frames, so keep compression artefacts small.
_MP4_OPTIONS = {"crf": "12", "preset": "veryfast"}


class FrameSink:
    """Streams RGB frames of one camera to disk, never holding the episode in memory."""

    def __init__(self, path: Path, encoding: str, fps: float, width: int, height: int):
        self.path = Path(path)
        self.encoding = encoding
        self.width, self.height = width, height
        self.count = 0
        if encoding == "mp4":
            import av

            self._container = av.open(str(self.path), mode="w")
            rate = (
                int(round(fps))
                if float(fps).is_integer()
                else __import__("fractions").Fraction(fps).limit_denominator(1000)
            )
            self._stream = self._container.add_stream("libx264", rate=rate, options=_MP4_OPTIONS)
            self._stream.width, self._stream.height = width, height
            self._stream.pix_fmt = "yuv444p"
        elif encoding == "png":
            self.path.mkdir(parents=True, exist_ok=True)
        else:
            raise ValueError(f"unknown frame encoding {encoding!r}; use 'mp4' or 'png'")

    def write(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.shape != (self.height, self.width, 3):
            raise ValueError(
                f"{self.path.name}: frame {self.count} has shape {frame.shape} dtype {frame.dtype}; "
                f"expected ({self.height}, {self.width}, 3) uint8 RGB"
            )
        if self.encoding == "mp4":
            import av

            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
            for packet in self._stream.encode(vf):
                self._container.mux(packet)
        else:
            from PIL import Image

            Image.fromarray(frame).save(self.path / f"{self.count:06d}.png", compress_level=1)
        self.count += 1

    def close(self) -> None:
        if self.encoding == "mp4":
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()


def iter_frames(path: Path, encoding: str) -> Iterator[np.ndarray]:
    """Yield the RGB frames of one camera, in order, one at a time."""
    path = Path(path)
    if encoding == "mp4":
        import av

        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                yield frame.to_ndarray(format="rgb24")
    elif encoding == "png":
        from PIL import Image

        for file in sorted(path.glob("*.png")):
            with Image.open(file) as im:
                yield np.asarray(im.convert("RGB"))
    else:
        raise ValueError(f"unknown frame encoding {encoding!r}")


def read_frames(path: Path, encoding: str, indices: Sequence[int]) -> list[np.ndarray]:
    """Frames at the given indices (any order, repeats allowed); decodes the video once."""
    wanted = sorted(set(int(i) for i in indices))
    if not wanted:
        return []
    if encoding == "png":
        from PIL import Image

        out = {}
        for i in wanted:
            file = Path(path) / f"{i:06d}.png"
            if not file.exists():
                raise IndexError(f"{file}: frame {i} missing")
            with Image.open(file) as im:
                out[i] = np.asarray(im.convert("RGB"))
    else:
        out = {}
        last = wanted[-1]
        targets = set(wanted)
        for i, frame in enumerate(iter_frames(path, encoding)):
            if i in targets:
                out[i] = frame
            if i >= last:
                break
        missing = [i for i in wanted if i not in out]
        if missing:
            raise IndexError(f"{path}: frames {missing[:5]} beyond the end of the video")
    return [out[int(i)] for i in indices]
