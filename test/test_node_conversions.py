"""Image message <-> array conversions of the node, for every supported encoding (no DDS)."""
import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from dptracker_ros.conversions import (
    ENCODINGS,
    ImageConversionError,
    compressed_to_frame,
    frame_to_image,
    image_to_frame,
    stamp_to_ns,
)

RNG = np.random.default_rng(7)
BGR = RNG.integers(0, 256, (6, 8, 3), dtype=np.uint8)


def message(pixels: np.ndarray, encoding: str, padding: int = 0, bigendian: bool = False) -> Image:
    height, width = pixels.shape[:2]
    rows = pixels.reshape(height, -1).view(np.uint8) if pixels.dtype == np.uint8 else \
        pixels.astype(">u2" if bigendian else "<u2").reshape(height, -1).view(np.uint8)
    rows = np.concatenate([rows, np.zeros((height, padding), np.uint8)], axis=1)
    return Image(height=height, width=width, encoding=encoding, is_bigendian=int(bigendian), step=rows.shape[1],
                 data=rows.tobytes())


def yuv422(luma: np.ndarray, order: str) -> np.ndarray:
    """Grey pixels of the given luma packed as UYVY or YUYV (neutral chroma 128)."""
    chroma = np.full_like(luma, 128)
    return np.stack((chroma, luma) if order == "uyvy" else (luma, chroma), -1)


@pytest.mark.parametrize("encoding, pixels, expected, color", [
    ("bgr8", BGR, BGR, "bgr"),
    ("rgb8", BGR[..., ::-1], BGR[..., ::-1], "rgb"),
    ("bgra8", np.dstack([BGR, np.full(BGR.shape[:2], 9, np.uint8)]), BGR, "bgr"),
    ("rgba8", np.dstack([BGR[..., ::-1], np.full(BGR.shape[:2], 9, np.uint8)]), BGR[..., ::-1], "rgb"),
    ("mono8", BGR[..., 0], np.repeat(BGR[..., :1], 3, -1), "bgr"),
    ("mono16", BGR[..., 0].astype(np.uint16) * 256 + 77, np.repeat(BGR[..., :1], 3, -1), "bgr"),
])
@pytest.mark.parametrize("padding", [0, 5], ids=["packed", "padded-rows"])
def test_exact_encodings(encoding, pixels, expected, color, padding):
    frame = image_to_frame(message(pixels, encoding, padding))
    assert frame.color == color and frame.image.shape == (6, 8, 3) and frame.image.dtype == np.uint8
    np.testing.assert_array_equal(frame.image, expected)


def test_mono16_big_endian():
    pixels = BGR[..., 0].astype(np.uint16) * 256
    frame = image_to_frame(message(pixels, "mono16", bigendian=True))
    np.testing.assert_array_equal(frame.image[..., 0], BGR[..., 0])


@pytest.mark.parametrize("encoding, order", [("yuv422", "uyvy"), ("yuv422_yuy2", "yuyv"), ("UYVY", "uyvy"),
                                             ("YUYV", "yuyv")])
def test_yuv422_variants(encoding, order):
    # Video-range luma (BT.601): 16 is black, 235 white; a wrong byte order would read chroma as luma.
    luma = np.linspace(16, 235, 6 * 8).round().astype(np.uint8).reshape(6, 8)
    frame = image_to_frame(message(yuv422(luma, order), encoding))
    assert frame.color == "bgr" and frame.image.shape == (6, 8, 3)
    grey = frame.image.astype(int)
    assert (grey.max(-1) - grey.min(-1)).max() <= 1
    expected = np.clip((luma.astype(float) - 16) * 255 / 219, 0, 255)
    assert np.abs(grey[..., 1] - expected).max() <= 2


def test_bgr8_is_a_view_without_copy():
    msg = message(BGR, "bgr8")
    assert np.shares_memory(image_to_frame(msg).image, np.frombuffer(msg.data, np.uint8))


@pytest.mark.parametrize("change, reason", [
    ({"encoding": "32FC1"}, "unsupported encoding '32FC1'"),
    ({"step": 10}, "step 10 is smaller than width 8"),
    ({"data": bytes(100)}, "data has 100 bytes, expected step 24 x height 6"),
    ({"height": 0, "data": b""}, "empty image"),
])
def test_bad_images_raise_with_the_reason(change, reason):
    msg = message(BGR, "bgr8")
    for name, value in change.items():
        setattr(msg, name, value)
    with pytest.raises(ImageConversionError, match=reason):
        image_to_frame(msg)


def test_yuv422_needs_even_width():
    msg = message(np.zeros((2, 3, 2), np.uint8), "yuv422")
    with pytest.raises(ImageConversionError, match="even width"):
        image_to_frame(msg)


@pytest.mark.parametrize("extension", [".png", ".jpg"])
def test_compressed_decodes_to_bgr(extension):
    ok, data = cv2.imencode(extension, BGR)
    assert ok
    frame = compressed_to_frame(CompressedImage(format=extension[1:], data=data.tobytes()))
    assert frame.color == "bgr" and frame.image.shape == BGR.shape
    if extension == ".png":
        np.testing.assert_array_equal(frame.image, BGR)


@pytest.mark.parametrize("data", [b"", b"\xff\xd8\xff garbage" * 10], ids=["empty", "corrupt"])
def test_corrupt_compressed_raises(data):
    with pytest.raises(ImageConversionError, match="could not decode"):
        compressed_to_frame(CompressedImage(format="jpeg", data=data))


@pytest.mark.parametrize("color", ["bgr", "rgb"])
def test_frame_to_image_round_trip(color):
    header = Header(frame_id="cam")
    header.stamp.sec, header.stamp.nanosec = 3, 5
    msg = frame_to_image(BGR, color, header)
    assert (msg.encoding, msg.step, msg.header.frame_id) == (f"{color}8", 24, "cam")
    assert stamp_to_ns(msg.header.stamp) == 3_000_000_005
    np.testing.assert_array_equal(image_to_frame(msg).image, BGR)


def test_every_encoding_is_tested():
    assert set(ENCODINGS) == {"bgr8", "rgb8", "bgra8", "rgba8", "mono8", "mono16", "yuv422", "yuv422_yuy2"}


@pytest.mark.parametrize("extension", [".png", ".jpg"])
def test_compressed_images_above_the_pixel_limit_are_refused_from_their_header(extension):
    _ok, data = cv2.imencode(extension, BGR)   # 8x6 = 48 px
    msg = CompressedImage(format=extension[1:], data=data.tobytes())
    assert compressed_to_frame(msg, max_pixels=48).image.shape == BGR.shape
    with pytest.raises(ImageConversionError, match="compressed image 8x6 has more than 47 pixels"):
        compressed_to_frame(msg, max_pixels=47)


def test_raw_images_above_the_pixel_limit_are_refused():
    assert image_to_frame(message(BGR, "bgr8"), max_pixels=48).image.shape == BGR.shape
    with pytest.raises(ImageConversionError, match="image 8x6 has more than 47 pixels"):
        image_to_frame(message(BGR, "bgr8"), max_pixels=47)
