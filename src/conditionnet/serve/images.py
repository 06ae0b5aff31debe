"""Image payloads of the service -> uint8 RGB arrays, with the size bound checked before any pixel is decoded.

Two forms (field `image`, or each entry of `images`):
- a string: a PNG, JPEG, WebP or BMP file, base64-encoded (a `data:image/...;base64,` prefix is allowed);
- an object `{"encoding": "rgb8", "width": W, "height": H, "data": base64}`: raw pixels, row-major, 3 bytes
  a pixel (what a ROS `sensor_msgs/Image` with encoding `rgb8` carries; `bgr8` and `mono8` are read too).
"""

from __future__ import annotations

import base64
import binascii
import io
import warnings

import numpy as np

from .errors import RequestError
from .limits import ServeLimits

FILE_FORMATS = ("PNG", "JPEG", "WEBP", "BMP")
RAW_CHANNELS = {"rgb8": 3, "bgr8": 3, "mono8": 1}


def _b64(text: str, where: str, max_bytes: int) -> bytes:
    if text.startswith("data:"):
        head, _, text = text.partition(",")
        if ";base64" not in head:
            raise RequestError(f"{where}: a data URL must be base64 (data:image/png;base64,...)")
    if len(text) > max_bytes * 4 // 3 + 4:
        raise RequestError(f"{where}: {len(text)} base64 characters exceed the request limit", 413)
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise RequestError(f"{where}: not valid base64 ({exc}); send the file's bytes base64-encoded") from None


def decode_file(text: str, where: str, limits: ServeLimits) -> np.ndarray:
    """A base64 PNG/JPEG/WebP/BMP -> (H, W, 3) uint8; the header's size is checked before decoding."""
    from PIL import Image

    data = _b64(text, where, limits.max_body_bytes)
    if not data:
        raise RequestError(f"{where}: empty image; send a PNG or JPEG file, base64-encoded")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(io.BytesIO(data), formats=FILE_FORMATS)
            check_size(img.width, img.height, where, limits)
            img.load()
            arr = np.asarray(img.convert("RGB"), dtype=np.uint8)
    except RequestError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise RequestError(
            f"{where}: the image header claims more than {limits.max_pixels} pixels; send a smaller frame", 413
        ) from None
    except Image.UnidentifiedImageError:
        raise RequestError(f"{where}: not a {'/'.join(FILE_FORMATS)} file; send one of these, base64-encoded") from None
    except Exception as exc:  # PIL raises many types for corrupt files; none of them is the server's fault
        raise RequestError(
            f"{where}: cannot decode the image ({type(exc).__name__}: {exc}); re-encode it as PNG or JPEG"
        ) from None
    return arr


def decode_raw(encoding: str, width: int, height: int, data: str, where: str, limits: ServeLimits) -> np.ndarray:
    """Raw rgb8 / bgr8 / mono8 pixels -> (H, W, 3) uint8."""
    if encoding not in RAW_CHANNELS:
        raise RequestError(f"{where}.encoding: {encoding!r} is not supported; use one of {', '.join(RAW_CHANNELS)}")
    if width < 1 or height < 1:
        raise RequestError(f"{where}: width and height must be >= 1, got {width} x {height}")
    check_size(width, height, where, limits)
    raw = _b64(data, f"{where}.data", limits.max_body_bytes)
    channels = RAW_CHANNELS[encoding]
    want = width * height * channels
    if len(raw) != want:
        raise RequestError(
            f"{where}.data: {len(raw)} bytes, but {width} x {height} {encoding} needs {want}; check width, height and encoding"
        )
    arr = np.frombuffer(raw, np.uint8).reshape(height, width, channels)
    if encoding == "bgr8":
        arr = arr[..., ::-1]
    elif encoding == "mono8":
        arr = np.repeat(arr, 3, axis=-1)
    return np.ascontiguousarray(arr)


def check_size(width: int, height: int, where: str, limits: ServeLimits) -> None:
    """Refuse (413) an image over the pixel limit or longer than `max_aspect` times its width (or height)."""
    if width * height > limits.max_pixels:
        raise RequestError(
            f"{where}: {width} x {height} = {width * height} pixels exceed the limit of {limits.max_pixels}; send a "
            "smaller frame (the model sees a 224 px square anyway)",
            413,
        )
    if max(width, height) > limits.max_aspect * min(width, height):
        raise RequestError(
            f"{where}: {width} x {height} is longer than {limits.max_aspect:g} times its short side; crop it "
            "(the model sees the centre square of the frame)",
            413,
        )


def decode_image(payload, where: str, limits: ServeLimits) -> np.ndarray:
    """One image payload (a base64 string, or a raw-pixel object with encoding/width/height/data)."""
    if isinstance(payload, str):
        return decode_file(payload, where, limits)
    return decode_raw(payload.encoding, payload.width, payload.height, payload.data, where, limits)
