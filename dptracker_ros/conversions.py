"""sensor_msgs images <-> numpy arrays, as pure functions (no DDS needed to test them).

Every supported encoding becomes an HxWx3 uint8 array plus its colour order
("bgr" or "rgb"), the two orders the tracker accepts, so rgb8 and bgr8 frames
reach the tracker as views of the message buffer, without a copy.
"""
from __future__ import annotations

import io
from typing import NamedTuple

import cv2
import numpy as np
import PIL.Image
from sensor_msgs.msg import CompressedImage, Image

from .errors import InputError

DEFAULT_MAX_PIXELS = 4096 * 4096


class ImageConversionError(InputError):
    """An image message that cannot be turned into a frame, with the reason."""


class Frame(NamedTuple):
    image: np.ndarray   # HxWx3 uint8
    color: str          # "bgr" or "rgb": channel order of ``image``


class _Encoding(NamedTuple):
    channels: int
    dtype: np.dtype
    cvt_code: int | None   # cv2.cvtColor code to 3 channels, None when already 3 channels
    color: str             # channel order after conversion


ENCODINGS: dict[str, _Encoding] = {
    "rgb8": _Encoding(3, np.dtype(np.uint8), None, "rgb"),
    "bgr8": _Encoding(3, np.dtype(np.uint8), None, "bgr"),
    "rgba8": _Encoding(4, np.dtype(np.uint8), cv2.COLOR_RGBA2RGB, "rgb"),
    "bgra8": _Encoding(4, np.dtype(np.uint8), cv2.COLOR_BGRA2BGR, "bgr"),
    "mono8": _Encoding(1, np.dtype(np.uint8), cv2.COLOR_GRAY2BGR, "bgr"),
    "mono16": _Encoding(1, np.dtype(np.uint16), cv2.COLOR_GRAY2BGR, "bgr"),
    "yuv422": _Encoding(2, np.dtype(np.uint8), cv2.COLOR_YUV2BGR_UYVY, "bgr"),        # UYVY
    "yuv422_yuy2": _Encoding(2, np.dtype(np.uint8), cv2.COLOR_YUV2BGR_YUY2, "bgr"),   # YUYV
}
# Names other drivers use for the same byte layouts (sensor_msgs image_encodings.hpp).
ENCODING_ALIASES = {"uyvy": "yuv422", "yuyv": "yuv422_yuy2"}


def stamp_to_ns(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds (the key frames are matched by)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _check_pixels(width: int, height: int, max_pixels: int, what: str) -> None:
    if width * height > max_pixels:
        raise ImageConversionError(f"{what} {width}x{height} has more than {max_pixels} pixels "
                                   "(parameter max_image_pixels)")


def image_to_frame(msg: Image, max_pixels: int = DEFAULT_MAX_PIXELS) -> Frame:
    """A sensor_msgs/Image as a frame; raises ImageConversionError naming what is wrong."""
    name = ENCODING_ALIASES.get(msg.encoding.lower(), msg.encoding.lower())
    encoding = ENCODINGS.get(name)
    if encoding is None:
        raise ImageConversionError(f"unsupported encoding {msg.encoding!r}; supported: {', '.join(ENCODINGS)}")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height == 0 or width == 0:
        raise ImageConversionError(f"empty image ({width}x{height})")
    _check_pixels(width, height, max_pixels, "image")
    if encoding.channels == 2 and width % 2:
        raise ImageConversionError(f"{msg.encoding} needs an even width, got {width}")
    row_bytes = width * encoding.channels * encoding.dtype.itemsize
    if step < row_bytes:
        raise ImageConversionError(
            f"step {step} is smaller than width {width} x {encoding.channels * encoding.dtype.itemsize} bytes "
            f"per pixel of {msg.encoding}")
    data = np.frombuffer(msg.data, np.uint8)
    if data.size != step * height:
        raise ImageConversionError(f"data has {data.size} bytes, expected step {step} x height {height} = "
                                   f"{step * height}")
    rows = data.reshape(height, step)[:, :row_bytes]
    pixels = rows.view(encoding.dtype.newbyteorder(">" if msg.is_bigendian else "<"))
    pixels = pixels.reshape(height, width, encoding.channels)
    if encoding.dtype == np.uint16:
        # Full 16-bit range to 8 bits, as cv_bridge scales mono16 -> mono8.
        pixels = (pixels >> 8).astype(np.uint8)
    if encoding.cvt_code is None:
        return Frame(pixels, encoding.color)
    return Frame(cv2.cvtColor(np.ascontiguousarray(pixels), encoding.cvt_code), encoding.color)


def compressed_to_frame(msg: CompressedImage, max_pixels: int = DEFAULT_MAX_PIXELS) -> Frame:
    """A sensor_msgs/CompressedImage (jpeg, png, ...) decoded by OpenCV, as a bgr frame.

    The size is read from the header first (Pillow, without decoding), so a small
    file that would decode to gigabytes (a decompression bomb) is refused unread.
    """
    data = bytes(msg.data)
    undecodable = ImageConversionError(f"could not decode {len(data)} bytes of compressed image "
                                       f"(format {msg.format!r}): corrupt or unsupported data")
    try:
        with PIL.Image.open(io.BytesIO(data)) as header:
            width, height = header.size
    except PIL.Image.DecompressionBombError:   # Pillow's own limit, far above max_pixels
        raise ImageConversionError(f"compressed image (format {msg.format!r}) decodes to more than "
                                   f"{max_pixels} pixels (parameter max_image_pixels)") from None
    except (OSError, ValueError, SyntaxError):
        raise undecodable from None
    _check_pixels(width, height, max_pixels, "compressed image")
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as error:
        raise ImageConversionError(f"OpenCV could not decode the {width}x{height} compressed image: "
                                   f"{str(error).strip().splitlines()[-1]}") from None
    if image is None:
        raise undecodable
    return Frame(image, "bgr")


def frame_to_image(image: np.ndarray, color: str, header) -> Image:
    """An HxWx3 uint8 array as a bgr8/rgb8 sensor_msgs/Image with ``header``."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ImageConversionError(f"expected an HxWx3 uint8 array, got {image.dtype} {image.shape}")
    msg = Image()
    msg.header = header
    msg.height, msg.width = image.shape[:2]
    msg.encoding = f"{color}8"
    msg.is_bigendian = 0
    msg.step = image.shape[1] * 3
    msg.data = np.ascontiguousarray(image).tobytes()
    return msg
