"""dptracker_ros.camera_geometry: rays through distorted cameras against OpenCV's projection, offsets, and
the CameraInfos it refuses."""
import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dptracker_ros import camera_geometry as geometry

WIDTH, HEIGHT = 640, 480
K = [520.0, 0.0, 322.5, 0.0, 515.0, 236.25, 0.0, 0.0, 1.0]
CAMERAS = {   # strong distortion, so that a few undistortion iterations would not do
    "plumb_bob": [-0.32, 0.14, 0.0012, -0.0007, -0.03],
    "rational_polynomial": [0.45, -0.12, 0.001, -0.0015, 0.02, 0.8, -0.05, 0.04],
    "equidistant": [0.08, -0.02, 0.01, -0.003],
}


def camera_info(model="plumb_bob", k=K, d=None, width=WIDTH, height=HEIGHT, binning=(0, 0), roi=(0, 0, 0, 0),
                p=(0.0,) * 12):
    x_offset, y_offset, roi_width, roi_height = roi
    return SimpleNamespace(distortion_model=model, k=list(k), d=list(CAMERAS[model] if d is None else d), p=list(p),
                           width=width, height=height, binning_x=binning[0], binning_y=binning[1],
                           roi=SimpleNamespace(x_offset=x_offset, y_offset=y_offset, width=roi_width,
                                               height=roi_height))


def scene_points():
    """Points in front of the camera towards the middle, the edges and the corners of the image."""
    x, y = np.meshgrid(np.linspace(-0.55, 0.55, 5), np.linspace(-0.4, 0.4, 5))
    rays = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], 1)
    return rays * np.linspace(2.0, 40.0, len(rays))[:, None]   # at different depths


def project(model, points):
    k, d = np.array(K).reshape(3, 3), np.array(CAMERAS[model])
    rvec = tvec = np.zeros(3)
    if model == "equidistant":
        pixels, _ = cv2.fisheye.projectPoints(points[:, None, :], rvec, tvec, k, d)
    else:
        pixels, _ = cv2.projectPoints(points, rvec, tvec, k, d)
    return pixels.reshape(-1, 2)


def angle_deg(a, b) -> float:
    cosine = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, cosine)))


def box_around(u, v, width=30.0, height=18.0):
    """A box (x, y, w, h) in Track coordinates whose centre is K's pixel (u, v)."""
    return u + 0.5 - width / 2, v + 0.5 - height / 2, width, height


@pytest.mark.parametrize("model", list(CAMERAS))
def test_direction_of_a_box_on_a_projected_point_is_the_points_ray(model):
    calibration = geometry.calibration_from_camera_info(camera_info(model))
    points = scene_points()
    for point, (u, v) in zip(points, project(model, points), strict=True):
        assert 0 <= u < WIDTH and 0 <= v < HEIGHT
        ray = geometry.direction(calibration, *geometry.box_centre(box_around(u, v)))
        assert np.linalg.norm(ray) == pytest.approx(1.0, abs=1e-12)
        assert angle_deg(ray, point) < 0.05, (model, point)


def test_optical_frame_axes_point_right_down_forward():
    calibration = geometry.calibration_from_camera_info(camera_info("plumb_bob", d=[]))
    right = geometry.direction(calibration, 600.0, 236.25)
    below = geometry.direction(calibration, 322.5, 470.0)
    ahead = geometry.direction(calibration, 322.5, 236.25)
    assert right[0] > 0 and below[1] > 0
    np.testing.assert_allclose(ahead, [0.0, 0.0, 1.0], atol=1e-12)
    azimuth, elevation = geometry.bearing(*right)
    assert azimuth == pytest.approx(math.atan2(600.0 - 322.5, 520.0)) and elevation == pytest.approx(0.0)
    assert geometry.bearing(*below)[1] < 0   # below the optical axis: negative elevation


def test_binning_and_roi_map_image_pixels_onto_the_calibrated_sensor():
    full = geometry.calibration_from_camera_info(camera_info("plumb_bob"))
    # A 2x2-binned 200x160 window whose top-left corner is full-resolution pixel (100, 80).
    binned = geometry.calibration_from_camera_info(camera_info("plumb_bob", binning=(2, 2), roi=(100, 80, 400, 320)))
    assert binned.image_size() == (200, 160)
    # Binned pixel (10, 20) is the centre of full pixels 120..121 and 120..121: (120.5, 120.5).
    np.testing.assert_allclose(geometry.direction(binned, 10.0, 20.0), geometry.direction(full, 120.5, 120.5),
                               atol=1e-12)
    cx, cy = binned.principal_point()
    assert binned.to_sensor(cx, cy) == pytest.approx((322.5, 236.25))


def test_offset_is_the_box_centre_from_the_principal_point_in_half_image_sizes():
    box = (400.0, 100.0, 40.0, 20.0)
    u, v = geometry.box_centre(box)
    assert (u, v) == (419.5, 109.5)
    calibration = geometry.calibration_from_camera_info(camera_info())
    x, y = geometry.offset(u, v, WIDTH, HEIGHT, calibration.principal_point())
    assert (x, y) == pytest.approx(((419.5 - 322.5) / 320, (109.5 - 236.25) / 240))
    # Without a calibration the principal point is the image centre: a box on it has offset 0, the
    # image's left and top edges are -1.
    assert geometry.offset(*geometry.box_centre((300, 220, 40, 40)), WIDTH, HEIGHT,
                           geometry.image_centre(WIDTH, HEIGHT)) == (0.0, 0.0)
    assert geometry.offset(-0.5, -0.5, WIDTH, HEIGHT, geometry.image_centre(WIDTH, HEIGHT)) == (-1.0, -1.0)


@pytest.mark.parametrize("info, reason", [
    (camera_info("kannala_brandt", d=[]), "unknown distortion model 'kannala_brandt'"),
    (camera_info(k=[0.0] * 9), "K is all zeros"),
    (camera_info(k=[520.0, 0, 320, 0, -515.0, 240, 0, 0, 1]), "not a camera matrix"),
    (camera_info(d=[0.1, 0.2]), "plumb_bob takes 5 distortion coefficients, D has 2"),
    (camera_info(d=[math.nan, 0, 0, 0, 0]), "NaN"),
    (camera_info(p=[math.inf] + [0.0] * 11), "K, D or P holds a NaN or an infinity"),
    (camera_info(k=[1e-320, 0, 320, 0, 1e-320, 240, 0, 0, 1]), "fx .+, fy .+ is too small to divide by"),
    (camera_info(roi=(4_000_000_000, 0, 0, 0)), r"ROI 640x480 at \(4000000000, 0\) lies outside the 640x480 sensor"),
    (camera_info(roi=(300, 80, 400, 320)), r"ROI 400x320 at \(300, 80\) lies outside"),
], ids=["model", "zero-k", "negative-fy", "d-length", "nan", "inf-p", "tiny-f", "roi-offset", "roi-overhangs"])
def test_unusable_camera_info_is_refused_with_the_reason(info, reason):
    with pytest.raises(geometry.CalibrationError, match=reason):
        geometry.calibration_from_camera_info(info)


@pytest.mark.parametrize("info, reason", [
    (camera_info("rational_polynomial", d=[1e20] * 8), "camera_info gives no finite ray at the box centre"),
    # 1 / fx overflows the ray's norm: it comes out as (0, 0, 0).
    (camera_info(k=[1e-300, 0, 320, 0, 1e-300, 240, 0, 0, 1], d=[]), "does not point forward"),
    # Consistent with OpenCV's model (the ray re-projects onto the box) but a ray near the optical axis
    # wherever the box is, the principal point included.
    (camera_info(d=[1e30, 1e30, 0, 0, 1e30]), r"does not invert at the box centre \(it stretches the image"),
    # Beyond the radius where this barrel model folds back, no ray maps onto the corner.
    (camera_info(d=[-0.5, 0, 0, 0, 0]), r"does not invert at the box centre \(its ray re-projects"),
], ids=["nan-ray", "zero-ray", "stretched", "folded"])
def test_no_direction_where_the_calibration_gives_no_meaningful_ray(info, reason):
    calibration = geometry.calibration_from_camera_info(info)   # accepted at arrival: only the ray tells
    corner, centre = (0.0, 0.0), (320.0, 240.0)
    for point in ((corner, centre) if "stretches" in reason else (corner,)):
        with pytest.raises(geometry.CalibrationError, match=reason):
            geometry.direction(calibration, *point)


def test_calibrations_of_equal_content_are_equal():
    a, b = (geometry.calibration_from_camera_info(camera_info()) for _ in range(2))
    assert a == b and a != geometry.calibration_from_camera_info(camera_info(d=[0.0] * 5))


def test_a_calibration_for_another_image_size_is_refused_at_the_frame():
    calibration = geometry.calibration_from_camera_info(camera_info(width=1280, height=960))
    with pytest.raises(geometry.CalibrationError, match="CameraInfo is for 1280x960 images, the image is 640x480"):
        geometry.check_image_size(calibration, WIDTH, HEIGHT)
    unsized = geometry.calibration_from_camera_info(camera_info(width=0, height=0))
    geometry.check_image_size(unsized, WIDTH, HEIGHT)   # a CameraInfo without a size fits any image


def test_ring_matches_by_stamp_and_falls_back_to_the_latest():
    ring = geometry.CameraInfoRing(size=3)
    assert ring.lookup(5) is None and ring.latest() is None
    for stamp in (1, 2, 3, 4):
        ring.add(stamp, stamp * 10)
    assert ring.lookup(3) == 30
    assert ring.lookup(1) == 40            # fell out of the ring: the latest
    assert ring.lookup(99) == ring.latest() == 40
