"""MP4 of the camera with the monitor's overlay (PyAV, H.264 yuv420p so ordinary players open it).

Each frame: the camera image scaled 2x, a header (frame, action, phase, expected state), a bar chart of
the current action's predicted probabilities, the 8-frame counter, and a red border while an anomaly
has just been detected.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path

import numpy as np

from conditionnet.datasets.format import CONDITION_CLASSES

BAR_COLOURS = ((60, 140, 230), (60, 190, 90), (220, 70, 60))


class OverlayVideoWriter:
    def __init__(self, path, fps: float, actions: Sequence[str], scale: int = 2, flash_frames: int = 10):
        import av

        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.stem + ".tmp.mp4")
        self.fps, self.actions, self.scale, self.flash_frames = fps, tuple(actions), int(scale), flash_frames
        self._container = av.open(str(self.tmp), mode="w")
        rate = Fraction(fps).limit_denominator(1000)
        self._stream = self._container.add_stream("libx264", rate=rate, options={"crf": "23", "preset": "veryfast"})
        self._stream.pix_fmt = "yuv420p"
        self._size = None
        self.count = 0
        self._font = None

    def _font_obj(self):
        if self._font is None:
            from PIL import ImageFont

            try:
                self._font = ImageFont.load_default(size=13)
            except TypeError:  # Pillow < 10.1
                self._font = ImageFont.load_default()
        return self._font

    def compose(self, image: np.ndarray, info: dict) -> np.ndarray:
        from PIL import Image, ImageDraw

        h, w = image.shape[:2]
        big = Image.fromarray(image).resize((w * self.scale, h * self.scale), Image.BILINEAR)
        W, H = big.size
        header, footer = 38, 58
        canvas = Image.new("RGB", (W, H + header + footer), (20, 20, 20))
        canvas.paste(big, (0, header))
        d = ImageDraw.Draw(canvas)
        font = self._font_obj()
        action, phase = info.get("action"), info.get("phase")
        d.text((6, 3), f"frame {info.get('frame')}  {'Idle' if action is None else action}", fill="white", font=font)
        if action is not None:
            exp = info.get("expected") or "not checked"
            role = info.get("role")
            extra = f"  [{role}]" if role and role != "nominal" else ""
            d.text((6, 20), f"phase {phase}  expects {exp}{extra}", fill=(200, 200, 200), font=font)
        probs = info.get("latest_probs")
        y0 = H + header + 6
        if probs is not None and action in self.actions:
            p = np.asarray(probs)[self.actions.index(action)]
            bw = (W - 12) // 3
            for k in range(3):
                x = 6 + k * bw
                d.rectangle([x, y0 + 18, x + int((bw - 8) * float(p[k])), y0 + 34], fill=BAR_COLOURS[k])
                d.text((x, y0), f"{CONDITION_CLASSES[k]} {float(p[k]):.2f}", fill="white", font=font)
        anomalies = info.get("anomalies") or []
        recent = [a for a in anomalies if 0 <= info.get("frame", 0) - a.tick < self.flash_frames]
        if recent:
            a = recent[-1]
            d.rectangle([0, header, W - 1, header + H - 1], outline=(255, 0, 0), width=5)
            d.text((6, y0 + 38), f"ANOMALY {a.action} ({a.phase}): {a.decision}"[:70], fill=(255, 90, 90), font=font)
        return np.asarray(canvas)

    def write(self, image: np.ndarray, info: dict) -> None:
        import av

        frame = self.compose(np.asarray(image, dtype=np.uint8), info)
        h, w = frame.shape[:2]
        frame = frame[: h - h % 2, : w - w % 2]  # yuv420p needs even sides
        if self._size is None:
            self._size = frame.shape[:2]
            self._stream.height, self._stream.width = self._size
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.count += 1

    def close(self) -> None:
        if self._container is None:
            return
        if self.count:
            for packet in self._stream.encode():
                self._container.mux(packet)
        self._container.close()
        self._container = None
        if self.count:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
