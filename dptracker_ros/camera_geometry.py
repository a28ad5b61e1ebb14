"""Where the tracked box is as seen from the camera: the ray towards it and its offset from the principal point.

No ROS here: a CameraInfo is read through its fields (``k``, ``d``, ``distortion_model``, ``width``,
``height``, ``binning_x``, ``binning_y``, ``roi``, ``p``), so rclpy's and rosbags' messages both work.
Undistortion is OpenCV's: ``cv2.undistortPoints`` for plumb_bob and rational_polynomial,
``cv2.fisheye.undistortPoints`` for equidistant. The ray uses K and D only: it is wanted in the
camera's optical frame (REP 103: x right, y down, z forward), and R and P would carry it into the
rectified frame of a stereo pair.

Pixel conventions: a Track's box is in continuous image coordinates, pixel (row i, column j) covering
[j, j+1) x [i, i+1); K (an OpenCV calibration) puts the centre of pixel (0, 0) at (0, 0). The centre of
box (x, y, w, h) is therefore the point (x + w/2 - 0.5, y + h/2 - 0.5) for K; ``box_centre`` converts.

A ray is only returned when it is finite, points forward, re-projects (OpenCV's forward model, same K and
D) onto the sensor point it came from, and the lens does not stretch the image absurdly there: a
CameraInfo with huge coefficients passes the first checks with a ray near the optical axis whatever the
box (the model maps a tiny angle onto many pixels).
"""
from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass, fields

import cv2
import numpy as np

# The distortion models of sensor_msgs/distortion_models.hpp that OpenCV undistorts, and their D lengths.
D_LENGTHS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}
# Iterate to convergence: OpenCV's default is 5 iterations, visibly short towards the corners of a
# strongly distorted lens (for the fisheye model the epsilon is an angle, radians).
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
MIN_FOCAL_PX = float(np.finfo(np.float64).tiny)   # a normal float: 1 / f of a denormal can overflow
MAX_REPROJECTION_PX = 1.0
# How much more than a pinhole of the same K the lens may magnify a small turn of the ray: real
# lenses stay within a few times; the degenerate CameraInfos seen reach 1e10.
MAX_STRETCH = 100.0
STRETCH_ANGLE_RAD = 1e-5


class CalibrationError(ValueError):
    """A CameraInfo that cannot be used, with the reason."""


@dataclass(frozen=True)
class Calibration:
    """A usable CameraInfo: K, D and how the published image sits on the calibrated sensor (REP 104)."""

    model: str
    k: np.ndarray                   # 3x3, full-resolution sensor pixels
    d: np.ndarray                   # empty: no distortion
    sensor_size: tuple[int, int]    # (width, height) calibrated; (0, 0): not given
    binning: tuple[int, int]
    roi_offset: tuple[int, int]
    roi_size: tuple[int, int]       # (0, 0): the whole sensor

    def image_size(self) -> tuple[int, int] | None:
        """(width, height) of the images this calibration describes, None when the CameraInfo does not say."""
        width, height = self.roi_size if all(self.roi_size) else self.sensor_size
        if not (width and height):
            return None
        return width // self.binning[0], height // self.binning[1]

    def to_sensor(self, u: float, v: float) -> tuple[float, float]:
        """An image point in full-resolution sensor pixels (binning and ROI undone; pixel centres at integers)."""
        (bx, by), (ox, oy) = self.binning, self.roi_offset
        return ox + (u + 0.5) * bx - 0.5, oy + (v + 0.5) * by - 0.5

    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in image pixels (the inverse of ``to_sensor``)."""
        (bx, by), (ox, oy) = self.binning, self.roi_offset
        return (self.k[0, 2] - ox + 0.5) / bx - 0.5, (self.k[1, 2] - oy + 0.5) / by - 0.5

    def __eq__(self, other) -> bool:   # the generated one cannot compare arrays
        return isinstance(other, Calibration) and all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    def describe(self) -> str:
        size = self.image_size()
        return f"{self.model}, {f'{size[0]}x{size[1]}' if size else 'image size not given'}"


def calibration_from_camera_info(msg) -> Calibration:
    """The Calibration of a sensor_msgs/CameraInfo; raises CalibrationError with the reason it is unusable."""
    model = msg.distortion_model
    if model not in D_LENGTHS:
        raise CalibrationError(f"unknown distortion model '{model}' (known: {', '.join(D_LENGTHS)})")
    k = np.asarray(msg.k, np.float64).reshape(3, 3)
    d = np.asarray(msg.d, np.float64)
    if not all(np.isfinite(m).all() for m in (k, d, np.asarray(msg.p, np.float64))):
        raise CalibrationError("K, D or P holds a NaN or an infinity")
    if not k.any():
        raise CalibrationError("K is all zeros (the camera is not calibrated)")
    if k[0, 0] <= 0 or k[1, 1] <= 0 or k[2].tolist() != [0.0, 0.0, 1.0]:
        raise CalibrationError(f"K {k.ravel().tolist()} is not a camera matrix (fx, fy > 0, last row 0 0 1)")
    if min(k[0, 0], k[1, 1]) < MIN_FOCAL_PX:
        raise CalibrationError(f"focal length fx {k[0, 0]:g}, fy {k[1, 1]:g} is too small to divide by")
    if len(d) not in (0, D_LENGTHS[model]):
        raise CalibrationError(f"{model} takes {D_LENGTHS[model]} distortion coefficients, D has {len(d)}")
    binning = (max(int(msg.binning_x), 1), max(int(msg.binning_y), 1))   # 0 means no binning
    roi, width, height = msg.roi, int(msg.width), int(msg.height)
    offset, size = (int(roi.x_offset), int(roi.y_offset)), (int(roi.width), int(roi.height))
    extent = size if all(size) else (width, height)
    if width and height and (offset[0] + extent[0] > width or offset[1] + extent[1] > height):
        raise CalibrationError(f"ROI {extent[0]}x{extent[1]} at ({offset[0]}, {offset[1]}) lies outside "
                               f"the {width}x{height} sensor")
    return Calibration(model, k, d, (width, height), binning, offset, size)


def check_image_size(calibration: Calibration, width: int, height: int) -> None:
    """Raises CalibrationError when ``calibration`` is for images of another size."""
    expected = calibration.image_size()
    if expected is not None and expected != (width, height):
        raise CalibrationError(f"CameraInfo is for {expected[0]}x{expected[1]} images, the image is "
                               f"{width}x{height}")


def box_centre(box) -> tuple[float, float]:
    """The centre of box (x, y, w, h) in K's pixel coordinates (pixel centres at integers)."""
    x, y, w, h = box
    return x + w / 2 - 0.5, y + h / 2 - 0.5


def _distortion(calibration: Calibration) -> np.ndarray | None:
    if len(calibration.d):
        return calibration.d
    return np.zeros(4) if calibration.model == "equidistant" else None


def _project(calibration: Calibration, rays: np.ndarray, distorted: bool = True) -> np.ndarray:
    """Sensor pixels (N x 2) of optical-frame rays (N x 3), through K and D (or K alone)."""
    zero = np.zeros(3)
    if not distorted:
        return cv2.projectPoints(rays, zero, zero, calibration.k, None)[0].reshape(-1, 2)
    if calibration.model == "equidistant":
        return cv2.fisheye.projectPoints(rays[:, None, :], zero, zero, calibration.k,
                                         _distortion(calibration))[0].reshape(-1, 2)
    return cv2.projectPoints(rays, zero, zero, calibration.k, _distortion(calibration))[0].reshape(-1, 2)


def direction(calibration: Calibration, u: float, v: float) -> np.ndarray:
    """Unit vector from the camera through image point (u, v), in the optical frame (x right, y down, z forward).

    Raises CalibrationError when the calibration gives no meaningful ray there."""
    sensor = np.array(calibration.to_sensor(u, v), np.float64)
    undistort = cv2.fisheye.undistortPoints if calibration.model == "equidistant" else cv2.undistortPoints
    x, y = undistort(sensor[None, None], calibration.k, _distortion(calibration), criteria=UNDISTORT_CRITERIA)[0, 0]
    with np.errstate(all="ignore"):   # overflows and NaNs fail the checks, no warnings wanted
        ray = np.array([x, y, 1.0]) / np.linalg.norm([x, y, 1.0])
        _check_ray(calibration, ray, sensor)
    return ray


def _check_ray(calibration: Calibration, ray: np.ndarray, sensor: np.ndarray) -> None:
    """Raises CalibrationError unless ``ray`` is one that ``sensor`` (full-sensor pixels) can mean."""
    if not np.isfinite(ray).all():
        raise CalibrationError("camera_info gives no finite ray at the box centre")
    if not ray[2] > 0:
        raise CalibrationError("camera_info gives a ray at the box centre that does not point forward")
    across = np.cross(ray, [1.0, 0.0, 0.0] if abs(ray[0]) < 0.9 else [0.0, 1.0, 0.0])
    across /= np.linalg.norm(across)
    rays = np.stack([ray, ray + STRETCH_ANGLE_RAD * across, ray + STRETCH_ANGLE_RAD * np.cross(ray, across)])
    pixels = _project(calibration, rays)
    error = float(np.linalg.norm(pixels[0] - sensor))
    if not error <= MAX_REPROJECTION_PX:   # also NaN
        raise CalibrationError(f"camera_info distortion does not invert at the box centre "
                               f"(its ray re-projects {error:.3g} px away)")
    pinhole = _project(calibration, rays, distorted=False)
    stretch = float(np.linalg.norm(pixels[1:] - pixels[0], axis=1).max()
                    / np.linalg.norm(pinhole[1:] - pinhole[0], axis=1).max())
    if not stretch <= MAX_STRETCH:
        raise CalibrationError(f"camera_info distortion does not invert at the box centre "
                               f"(it stretches the image {stretch:.3g} times there)")


def image_centre(width: int, height: int) -> tuple[float, float]:
    """The principal point assumed without a calibration, in K's pixel coordinates."""
    return (width - 1) / 2, (height - 1) / 2


def offset(u: float, v: float, width: int, height: int, principal_point: tuple[float, float]) -> tuple[float, float]:
    """(u, v) from the principal point in half image sizes: x = (u - cx) / (width / 2), y = (v - cy) / (height / 2)."""
    cx, cy = principal_point
    return (u - cx) / (width / 2), (v - cy) / (height / 2)


def bearing(x: float, y: float, z: float) -> tuple[float, float]:
    """Azimuth (positive right) and elevation (positive up), radians, of an optical-frame direction."""
    return math.atan2(x, z), math.atan2(-y, math.hypot(x, z))


class CameraInfoRing:
    """The latest CameraInfos by stamp: the executor adds, the worker looks up (hence the lock).

    An entry is a Calibration, or the CalibrationError that says why that CameraInfo is unusable.
    """

    def __init__(self, size: int = 10):
        self._lock = threading.Lock()
        self._entries: collections.deque[tuple[int, Calibration | CalibrationError]] = collections.deque(maxlen=size)

    def add(self, stamp_ns: int, entry: Calibration | CalibrationError) -> None:
        with self._lock:
            self._entries.append((stamp_ns, entry))

    def lookup(self, stamp_ns: int) -> Calibration | CalibrationError | None:
        """The entry with the frame's stamp; else the latest (a static calibration); None before any."""
        with self._lock:
            for stamp, entry in reversed(self._entries):
                if stamp == stamp_ns:
                    return entry
            return self._entries[-1][1] if self._entries else None

    def latest(self) -> Calibration | CalibrationError | None:
        with self._lock:
            return self._entries[-1][1] if self._entries else None
