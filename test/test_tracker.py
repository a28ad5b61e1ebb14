"""The tracker against the official tracker's boxes and crops, and its input checks."""
import dataclasses
import json
import pathlib
import time

import cv2
import numpy as np
import pytest
import torch

from dptracker_core.crop import sample_target
from dptracker_core.images import read_rgb
from dptracker_core.model import CheckpointError, build_model, save_checkpoint
from dptracker_core.model.reference import reference_model, reference_path, run_sequence
from dptracker_core.tracker import (
    AppearanceConfig,
    ConfidenceConfig,
    OnTargetModel,
    RedetectionConfig,
    SizeUpdateConfig,
    Stage,
    Tracker,
    TrackerConfig,
    TrackerInputError,
    TrackerNotInitializedError,
    TrackerSettings,
    TrackState,
    set_torch_threads,
    stored_tracker_settings,
    tracker_settings_from_flat,
    with_redetection,
)
from dptracker_core.tracker.postprocess import bound_size, clip_box, damp_aspect, damp_size
from dptracker_core.tracker.tracker import REMOVED_OPTIONS


@pytest.fixture(scope="module", params=[pytest.param("b", marks=pytest.mark.slow), "t"])
def variant_model(request):
    return request.param, reference_model(request.param)


@pytest.mark.parametrize("open_loop", [False, True], ids=["closed_loop", "gt_state"])
def test_boxes_match_official_tracker(variant_model, reference_frames, reference_init_box, open_loop):
    variant, model = variant_model
    name = f"track_{variant}_gtstate.txt" if open_loop else f"track_{variant}.txt"
    expected = np.loadtxt(reference_path(name), delimiter=",")
    ground_truth = np.loadtxt(reference_path("seq", "groundtruth.txt"), delimiter=",") if open_loop else None
    boxes = run_sequence(Tracker(model), reference_frames, reference_init_box, ground_truth)
    np.testing.assert_allclose(boxes, expected, rtol=0, atol=1e-3)


def test_bgr_input_gives_the_same_boxes(reference_frames, reference_init_box):
    model = reference_model("t")
    rgb = run_sequence(Tracker(model), reference_frames[:6], reference_init_box)
    bgr = run_sequence(Tracker(model, color="bgr"), [f[:, :, ::-1] for f in reference_frames[:6]], reference_init_box)
    np.testing.assert_array_equal(rgb, bgr)


def test_crops_match_official(reference_frames):
    for record in json.loads(reference_path("crops", "crops.json").read_text()):
        frame_number = int(record["file"].split("frame")[1][:4])
        factor = 2.0 if record["output_sz"] == 128 else 4.0
        crop = sample_target(reference_frames[frame_number - 1], record["state_in"], factor, record["output_sz"])
        assert (crop.crop_size, crop.x1, crop.y1) == (record["crop_sz"], record["x1"], record["y1"])
        assert crop.resize_factor == record["resize_factor"]
        np.testing.assert_array_equal(crop.patch, read_rgb(reference_path("crops", record["file"])))


@pytest.fixture(scope="module")
def tiny_tracker():
    return Tracker(reference_model("t"))


@pytest.mark.parametrize("box,reason", [
    ((10, 10, 0, 20), "positive width and height"),
    ((10, 10, 20, -5), "positive width and height"),
    ((float("nan"), 10, 20, 20), "non-finite"),
    ((400, 10, 20, 20), "centre outside"),
    ((10, -50, 20, 20), "centre outside"),
    ((1, 2, 3), "four numbers"),
])
def test_bad_boxes_are_refused(tiny_tracker, reference_frames, box, reason):
    with pytest.raises(TrackerInputError, match=reason):
        tiny_tracker.initialize(reference_frames[0], box)


@pytest.mark.parametrize("image,reason", [
    (np.zeros((240, 320), np.uint8), "HxWx3"),
    (np.zeros((240, 320, 4), np.uint8), "HxWx3"),
    (np.zeros((240, 320, 3), np.float32), "uint8"),
    (np.zeros((1, 1, 3), np.uint8), "1x1 is too small to track in"),
])
def test_bad_images_are_refused(tiny_tracker, image, reason):
    with pytest.raises(TrackerInputError, match=reason):
        tiny_tracker.initialize(image, (10, 10, 20, 20))


def test_frame_size_change_needs_initialize(reference_frames, reference_init_box):
    tracker = Tracker(reference_model("t"))
    tracker.initialize(reference_frames[0], reference_init_box)
    with pytest.raises(TrackerInputError, match="frame size changed from 320x240 to 640x480"):
        tracker.track(cv2.resize(reference_frames[1], (640, 480)))
    tracker.initialize(cv2.resize(reference_frames[1], (640, 480)), reference_init_box)
    fresh = Tracker(reference_model("t"))
    fresh.initialize(cv2.resize(reference_frames[1], (640, 480)), reference_init_box)
    frame = cv2.resize(reference_frames[2], (640, 480))
    assert tracker.track(frame) == fresh.track(frame)   # the refused frame left nothing behind


def test_track_before_initialize_raises():
    with pytest.raises(TrackerNotInitializedError, match="before initialize"):
        Tracker(reference_model("t")).track(np.zeros((240, 320, 3), np.uint8))


def test_confidence_state_goes_lost_and_recovers(reference_frames, reference_init_box):
    confidence = ConfidenceConfig(lost_score=1.1, found_score=2.0, lost_frames=2)
    tracker = Tracker(reference_model("t"), settings=TrackerSettings(confidence=confidence))
    tracker.initialize(reference_frames[0], reference_init_box)
    states = [tracker.track(reference_frames[k]).state for k in range(1, 4)]
    assert states == [TrackState.TRACKING, TrackState.LOST, TrackState.LOST]
    tracker.set_confidence(ConfidenceConfig(lost_score=0.0, found_score=0.0))
    assert tracker.track(reference_frames[4]).state == TrackState.TRACKING
    with pytest.raises(ValueError, match="must not exceed found_score"):
        ConfidenceConfig(lost_score=0.5, found_score=0.4)
    with pytest.raises(ValueError, match="lost_frames"):
        ConfidenceConfig(lost_frames=0)


def test_reinitialize_starts_over(reference_frames, reference_init_box):
    tracker = Tracker(reference_model("t"))
    first = run_sequence(tracker, reference_frames[:4], reference_init_box)
    second = run_sequence(tracker, reference_frames[:4], reference_init_box)
    np.testing.assert_array_equal(first, second)


def test_colour_order_can_change_per_call(reference_frames, reference_init_box):
    model = reference_model("t")
    bgr_frames = [f[:, :, ::-1] for f in reference_frames[:4]]
    by_construction = run_sequence(Tracker(model, color="bgr"), bgr_frames, reference_init_box)
    tracker = Tracker(model)
    tracker.initialize(bgr_frames[0], reference_init_box, color="bgr")
    per_call = [list(reference_init_box)] + [list(tracker.track(f, color="bgr").box) for f in bgr_frames[1:]]
    np.testing.assert_array_equal(per_call, by_construction)
    assert tracker.color == "rgb"   # the call's order did not stick
    with pytest.raises(ValueError, match="color must be"):
        tracker.track(reference_frames[4], color="yuv")


def test_loading_a_tracker_leaves_the_process_thread_count_alone(tiny_checkpoint):
    before = torch.get_num_threads()
    Tracker.from_checkpoint(tiny_checkpoint, backend="torch", num_threads=before + 1)   # torch: no export
    assert torch.get_num_threads() == before
    set_torch_threads(before + 1)
    try:
        assert torch.get_num_threads() == before + 1
    finally:
        set_torch_threads(before)


def test_damp_size_keeps_the_centre_and_interpolates_the_size_in_log_scale():
    previous, box = [10.0, 20.0, 40.0, 10.0], [100.0, 50.0, 160.0, 40.0]
    damped = damp_size(previous, box, 0.5)
    np.testing.assert_allclose(damped[2:], [80.0, 20.0])             # sqrt(40 * 160), sqrt(10 * 40)
    np.testing.assert_allclose([damped[0] + damped[2] / 2, damped[1] + damped[3] / 2], [180.0, 70.0])
    np.testing.assert_allclose(damp_size(previous, box, 1.0), box)


def _second_frame_box(model, stages, frames, init_box):
    """The second frame's box from a tracker with ``stages`` on ``model``."""
    tracker = Tracker(model, settings=TrackerSettings(stages=stages))
    tracker.initialize(frames[0], init_box)
    return np.array(tracker.track(frames[1]).box)


def _official_and_staged_first_boxes(stages, frames, init_box):
    """The second frame's box from the official tracker and from one with ``stages``."""
    model = reference_model("t")
    return [_second_frame_box(model, (), frames, init_box), _second_frame_box(model, stages, frames, init_box)]


def test_size_update_rate_damps_the_networks_size_and_not_its_centre(reference_frames, reference_init_box):
    network, ours = _official_and_staged_first_boxes((SizeUpdateConfig(rate=0.25),), reference_frames,
                                                     reference_init_box)
    np.testing.assert_allclose(ours[:2] + ours[2:] / 2, network[:2] + network[2:] / 2, atol=1e-9)
    np.testing.assert_allclose(ours[2:], np.array(reference_init_box[2:]) ** 0.75 * network[2:] ** 0.25, rtol=1e-9)
    assert not np.allclose(ours[2:], network[2:])
    with pytest.raises(ValueError, match="rate must be in"):
        SizeUpdateConfig(rate=0.0)


def test_damp_aspect_keeps_the_centre_and_area_and_interpolates_the_shape_in_log_scale():
    previous, box = [0.0, 0.0, 40.0, 10.0], [100.0, 50.0, 20.0, 20.0]        # aspect 4, then 1
    damped = damp_aspect(previous, box, 0.5)
    np.testing.assert_allclose(damped[2] / damped[3], 2.0)                   # sqrt(4 * 1)
    np.testing.assert_allclose(damped[2] * damped[3], 400.0)
    np.testing.assert_allclose([damped[0] + damped[2] / 2, damped[1] + damped[3] / 2], [110.0, 60.0])
    np.testing.assert_allclose(damp_aspect(previous, box, 0.0)[2:], [40.0, 10.0])
    np.testing.assert_allclose(damp_aspect(previous, box, 1.0), box)


def test_aspect_update_rate_keeps_the_first_frames_shape_at_zero(reference_frames, reference_init_box):
    network, ours = _official_and_staged_first_boxes((SizeUpdateConfig(aspect_rate=0.0),), reference_frames,
                                                     reference_init_box)
    np.testing.assert_allclose(ours[:2] + ours[2:] / 2, network[:2] + network[2:] / 2, atol=1e-9)
    np.testing.assert_allclose(ours[2] * ours[3], network[2] * network[3], rtol=1e-9)
    np.testing.assert_allclose(ours[2] / ours[3], reference_init_box[2] / reference_init_box[3], rtol=1e-9)
    assert not np.isclose(network[2] / network[3], reference_init_box[2] / reference_init_box[3])
    with pytest.raises(ValueError, match="aspect_rate"):
        SizeUpdateConfig(aspect_rate=1.5)


def test_bound_size_keeps_the_centre_and_each_side_within_the_factor_of_the_first_frames():
    initial, box = (0.0, 0.0, 40.0, 20.0), [100.0, 100.0, 200.0, 5.0]
    bounded = bound_size(initial, box, 2.0)
    np.testing.assert_allclose(bounded[2:], [80.0, 10.0])
    np.testing.assert_allclose([bounded[0] + bounded[2] / 2, bounded[1] + bounded[3] / 2], [200.0, 102.5])
    np.testing.assert_allclose(bound_size(initial, [5.0, 5.0, 50.0, 30.0], 2.0), [5.0, 5.0, 50.0, 30.0])


def test_max_size_change_bounds_the_tracked_size_and_leaves_the_centre(reference_frames, reference_init_box):
    network, ours = _official_and_staged_first_boxes((SizeUpdateConfig(max_change=1.01),), reference_frames,
                                                     reference_init_box)
    np.testing.assert_allclose(ours[:2] + ours[2:] / 2, network[:2] + network[2:] / 2, atol=1e-9)
    ratios = ours[2:] / np.array(reference_init_box[2:])
    assert np.all(ratios <= 1.01 + 1e-9) and np.all(ratios >= 1 / 1.01 - 1e-9)
    assert not np.allclose(ours[2:], network[2:])           # the network's size was outside the bound
    with pytest.raises(ValueError, match="max_change"):
        SizeUpdateConfig(max_change=0.5)


def test_clip_margin_keeps_at_least_one_pixel_of_the_box_on_the_image():
    assert clip_box([700.0, 500.0, 40.0, 30.0], 480, 640, margin=1)[2:] == [1, 1]
    with pytest.raises(ValueError, match="clip_margin"):
        TrackerConfig(clip_margin=0)


def test_checkpoint_carries_its_tracker_settings(tmp_path, tiny_checkpoint):
    assert Tracker.from_checkpoint(tiny_checkpoint, backend="torch").settings == TrackerSettings()
    path = tmp_path / "tuned.pth"
    save_checkpoint(path, build_model("t", mine=False), tracker={"size_update_rate": 0.4})
    assert Tracker.from_checkpoint(path, backend="torch").settings.stages == (SizeUpdateConfig(rate=0.4),)
    assert stored_tracker_settings(path, lost_frames=7) == TrackerSettings(confidence=ConfidenceConfig(lost_frames=7),
                                                                           stages=(SizeUpdateConfig(rate=0.4),))
    explicit = TrackerSettings(confidence=ConfidenceConfig(lost_score=0.1))
    assert Tracker.from_checkpoint(path, backend="torch", settings=explicit).settings is explicit
    for settings, reason in (({"size_rate": 0.4}, "unknown tracker settings size_rate"),
                             ({"size_update_rate": 2}, "(0, 1]"),
                             ({"window_power": 2.0}, "would change the boxes: window_power=2.0")):
        save_checkpoint(path, build_model("t", mine=False), tracker=settings)
        with pytest.raises(CheckpointError, match=reason.replace("(", r"\(").replace("]", r"\]")):
            Tracker.from_checkpoint(path, backend="torch")


def test_track_says_where_its_time_went(tiny_tracker, reference_frames, reference_init_box):
    tiny_tracker.initialize(reference_frames[0], reference_init_box)
    started = time.perf_counter()
    tiny_tracker.track(reference_frames[1])
    elapsed = time.perf_counter() - started
    timing = tiny_tracker.timing
    assert all(part > 0 for part in timing) and timing.network_s > timing.crop_s
    assert sum(timing) <= elapsed


def _textured(height: int, width: int, seed: int) -> np.ndarray:
    noise = np.random.default_rng(seed).integers(0, 256, (height // 4, width // 4, 3), dtype=np.uint8)
    return cv2.resize(noise, (width, height), interpolation=cv2.INTER_LINEAR)


def test_appearance_prior_scores_the_cell_where_the_template_lies():
    from dptracker_core.tracker.appearance import AppearancePrior, grey_levels

    image = _textured(256, 256, 3)
    crop = grey_levels(image)
    prior = AppearancePrior(image, (150, 60, 40, 30))          # centred at (170, 75): cell (4, 10)
    scores = prior.cell_scores(crop, (40, 30), 16)
    assert scores.shape == (1, 1, 16, 16)
    assert np.unravel_index(int(scores.argmax()), (16, 16)) == (4, 10)
    assert float(scores.max()) == pytest.approx(1.0, abs=1e-3)
    assert float(scores.flatten().sort().values[-3]) < 0.9      # elsewhere it does not match
    # The scale search: the same scene 10 % larger (as a camera zooming in gives it) matches a larger box.
    zoomed = grey_levels(cv2.resize(image, None, fx=1.1, fy=1.1, interpolation=cv2.INTER_LINEAR))
    centre = (170 * 1.1, 75 * 1.1)
    assert prior.best_scale(zoomed, centre, (40, 30), (1 / 1.05, 1.0, 1.05))[0] == 1.05
    assert prior.best_scale(crop, (170, 75), (44, 33), (1 / 1.05, 1.0, 1.05))[0] == pytest.approx(1 / 1.05)
    assert prior.best_scale(crop, (170, 75), (40, 30), (1 / 1.05, 1.0, 1.05))[0] == 1.0
    flat = AppearancePrior(np.full((64, 64, 3), 90, np.uint8), (10, 10, 20, 20))
    assert torch.equal(flat.cell_scores(crop, (40, 30), 16), torch.zeros(1, 1, 16, 16))
    with pytest.raises(ValueError, match="no pixels"):
        AppearancePrior(image, (300, 300, 10, 10))


def test_scale_search_reports_where_the_template_matched_best_within_its_reach():
    from dptracker_core.tracker.appearance import AppearancePrior, grey_levels

    image = _textured(256, 256, 3)
    prior = AppearancePrior(image, (150, 60, 40, 30))                      # centred at (170, 75)
    crop = grey_levels(image)
    for guess in ((170.0, 75.0), (167.0, 77.0), (172.4, 72.6)):
        scale, match, matched = prior.best_scale(crop, guess, (40, 30), (1 / 1.03, 1.0, 1.03))
        assert scale == 1.0 and match == pytest.approx(1.0, abs=1e-3)
        np.testing.assert_allclose(matched, (170.0, 75.0), atol=0.5)
    # Beyond the reach it cannot get there: it answers within 4 pixels of the guess.
    _, match, matched = prior.best_scale(crop, (160.0, 75.0), (40, 30), (1.0,))
    assert match < 0.99 and np.abs(np.subtract(matched, (160.0, 75.0))).max() <= 4.0
    # Nor where the crop's edge cuts the search short on one side: the target lies 9 pixels right.
    edge = AppearancePrior(image, (10, 60, 40, 30))                        # centred at (30, 75)
    _, _, matched = edge.best_scale(crop, (21.0, 75.0), (40, 30), (1.0,))
    assert np.abs(np.subtract(matched, (21.0, 75.0))).max() <= 4.0


def test_appearance_centre_rate_moves_the_box_towards_the_templates_best_match(reference_frames, reference_init_box):
    model = reference_model("t")
    boxes = {}
    for rate, centre_gate in ((0.0, -1.0), (0.5, -1.0), (1.0, -1.0), (1.0, 1.0)):
        stage = AppearanceConfig(weight=3.0, scale_step=0.03, centre_rate=rate, centre_min_match=centre_gate)
        boxes[rate, centre_gate] = _second_frame_box(model, (stage,), reference_frames, reference_init_box)
    crop = sample_target(reference_frames[1], reference_init_box, 4.0, 256)
    np.testing.assert_allclose(boxes[1.0, 1.0], boxes[0.0, -1.0])           # no match is that sure
    boxes = {rate: box for (rate, centre_gate), box in boxes.items() if centre_gate == -1.0}
    np.testing.assert_allclose(boxes[1.0][2:], boxes[0.0][2:])            # the same size
    shift = boxes[1.0][:2] - boxes[0.0][:2]
    assert 0.0 < np.abs(shift).max() <= 4.5 / crop.resize_factor          # moved, by at most the reach
    np.testing.assert_allclose(boxes[0.5][:2] - boxes[0.0][:2], 0.5 * shift, atol=1e-6)
    with pytest.raises(ValueError, match="centre_rate must be in"):
        AppearanceConfig(weight=3.0, scale_step=0.03, centre_rate=2.0)
    with pytest.raises(ValueError, match="centre_min_match must be in"):
        AppearanceConfig(weight=3.0, scale_step=0.03, centre_rate=1.0, centre_min_match=1.5)


def test_appearance_blur_keeps_the_match_under_sensor_noise():
    from dptracker_core.tracker.appearance import AppearancePrior, grey_levels

    image = _textured(256, 256, 3)
    noise = np.random.default_rng(5).normal(0.0, 70.0, image.shape)
    noisy = np.clip(image + noise, 0, 255).astype(np.uint8)      # a night frame's sensor noise
    box, size = (150, 60, 40, 30), (40, 30)
    sharp, smoothed = AppearancePrior(image, box), AppearancePrior(image, box, blur=2.0)
    assert np.array_equal(sharp.crop_levels(noisy), grey_levels(noisy))   # 0: matched as it is
    at_target = {}
    for name, prior in (("sharp", sharp), ("smoothed", smoothed)):
        scores = prior.cell_scores(prior.crop_levels(noisy), size, 16)
        assert np.unravel_index(int(scores.argmax()), (16, 16)) == (4, 10)
        at_target[name] = float(scores[0, 0, 4, 10])
    assert at_target["smoothed"] > at_target["sharp"] + 0.2
    with pytest.raises(ValueError, match="blur must be in"):
        AppearanceConfig(weight=3.0, blur=-1.0)


def test_appearance_weight_chooses_the_peak_where_the_first_frames_target_matches():
    from dptracker_core.crop import sample_target
    from dptracker_core.tracker.appearance import AppearancePrior, grey_levels
    from dptracker_core.tracker.postprocess import clip_box, map_box_back

    # A photograph-like frame, then the same frame moved as a camera pan moves it.
    first = _textured(360, 480, 7)
    moved = np.roll(first, (18, 30), axis=(0, 1))
    box = [200.0, 150.0, 48.0, 40.0]
    model = reference_model("t")
    official = Tracker(model)
    official.initialize(first, box)
    crop = sample_target(moved, box, official.config.search_factor, official.config.search_size)
    search = official.network_input(crop.patch)
    peak = official.backend.predict(official._template, search, official._ce_mask, official.window)
    hann_scores = (official.window * peak.score_map).flatten()
    size_in_crop = (box[2] * crop.resize_factor, box[3] * crop.resize_factor)
    target_cell = int(AppearancePrior(first, box).cell_scores(grey_levels(crop.patch), size_in_crop, 16).argmax())
    assert target_cell != int(hann_scores.argmax())          # the (untrained) network looks elsewhere
    # The network's box read at the matching cell (a window that is 1 there and 0 elsewhere).
    only_target = torch.zeros_like(official.window).flatten()
    only_target[target_cell] = 1.0
    at_target = official.backend.predict(official._template, search, official._ce_mask, only_target.view(1, 1, 16, 16))
    pred_box = (at_target.box.view(-1, 4).mean(dim=0) * 256 / crop.resize_factor).tolist()
    expected = clip_box(map_box_back(box, pred_box, 256, crop.resize_factor), 360, 480)
    prior = Tracker(model, settings=TrackerSettings(stages=(AppearanceConfig(weight=40.0),)))
    prior.initialize(first, box)
    result = prior.track(moved)
    np.testing.assert_allclose(result.box, expected, atol=1e-4)
    assert not np.allclose(official.track(moved).box, expected, atol=1.0)
    assert result.score == pytest.approx(float(hann_scores.max()))   # the official peak's score
    with pytest.raises(ValueError, match="weight must be in"):
        AppearanceConfig(weight=-1.0)


def test_appearance_scale_step_scales_the_box_to_the_size_the_template_matches():
    # The scene zooms in by 8 % while the (untrained) network's size is damped away: only the scale
    # search can follow, one step per frame.
    first = _textured(360, 480, 11)
    box = [200.0, 150.0, 48.0, 40.0]
    centre = (box[0] + box[2] / 2, box[1] + box[3] / 2)
    zoom = cv2.getRotationMatrix2D(centre, 0.0, 1.08)
    zoomed = cv2.warpAffine(first, zoom, (480, 360), flags=cv2.INTER_LINEAR)
    model = reference_model("t")
    sizes = {}
    for step in (0.0, 0.04):
        stages = (SizeUpdateConfig(rate=0.001), AppearanceConfig(weight=3.0, scale_step=step))
        tracker = Tracker(model, settings=TrackerSettings(stages=stages))
        tracker.initialize(first, box)
        sizes[step] = [tracker.track(zoomed).box[2] / box[2] for _ in range(3)]
    assert sizes[0.0] == pytest.approx([1.0] * 3, abs=0.01)
    assert sizes[0.04][0] == pytest.approx(1.04, abs=0.01)      # one step up
    assert sizes[0.04][1] == pytest.approx(1.04 ** 2, abs=0.01)  # then the one closest to 1.08
    assert abs(sizes[0.04][2] - 1.08) < 0.05
    with pytest.raises(ValueError, match="scale_step must be in"):
        AppearanceConfig(weight=3.0, scale_step=1.0)


def test_appearance_scale_min_match_steps_only_where_the_template_still_matches():
    # The zoom of the test above, seen through noise: the template still matches, less well.
    first = _textured(360, 480, 11)
    box = [200.0, 150.0, 48.0, 40.0]
    centre = (box[0] + box[2] / 2, box[1] + box[3] / 2)
    zoomed = cv2.warpAffine(first, cv2.getRotationMatrix2D(centre, 0.0, 1.08), (480, 360), flags=cv2.INTER_LINEAR)
    noise = np.random.default_rng(3).normal(0.0, 40.0, zoomed.shape)
    noisy = np.clip(zoomed + noise, 0, 255).astype(np.uint8)
    model = reference_model("t")
    sizes = {}
    for min_match in (-1.0, 0.3, 0.9):
        appearance = AppearanceConfig(weight=3.0, scale_step=0.04, scale_min_match=min_match)
        tracker = Tracker(model, settings=TrackerSettings(stages=(SizeUpdateConfig(rate=0.001), appearance)))
        tracker.initialize(first, box)
        sizes[min_match] = tracker.track(noisy).box[2] / box[2]
    assert sizes[-1.0] == pytest.approx(1.04, abs=0.01)
    assert sizes[0.3] == sizes[-1.0]                         # the match is above 0.3: it steps
    assert sizes[0.9] == pytest.approx(1.0, abs=0.01)       # and below 0.9: the size stays
    with pytest.raises(ValueError, match="scale_min_match must be in"):
        AppearanceConfig(weight=3.0, scale_step=0.04, scale_min_match=1.5)


# The bundled checkpoint's settings as it stores them (flat), and the stages they are.
BUNDLED_ON_TARGET = OnTargetModel((1.17554, 1.79978, -0.887699, 1.55886, 3.59015, -0.923044, -0.725248), -2.26875)
BUNDLED_FLAT = {"size_update_rate": 0.1, "appearance_weight": 3.0, "appearance_scale_step": 0.03,
                "appearance_scale_min_match": 0.5, "max_size_change": 2.0, "appearance_centre_rate": 1.0,
                "appearance_centre_min_match": 0.7, "on_target_weights": list(BUNDLED_ON_TARGET.weights),
                "on_target_bias": BUNDLED_ON_TARGET.bias, "lost_score": 0.5, "found_score": 0.7,
                "redetection": True}
BUNDLED_STAGES = (SizeUpdateConfig(rate=0.1, max_change=2.0),
                  AppearanceConfig(weight=3.0, scale_step=0.03, scale_min_match=0.5, centre_rate=1.0,
                                   centre_min_match=0.7),
                  RedetectionConfig())
BUNDLED_CONFIDENCE = ConfidenceConfig(lost_score=0.5, found_score=0.7, on_target=BUNDLED_ON_TARGET)
# The confidence state of the tracker before its on-target model: the peak score, 0.25 / 0.4.
PEAK_SCORE_STATE = ConfidenceConfig()
# Every option of the core, the confidence state and both stages off its default (with the bound tight
# enough to act after the appearance scale search).
EVERY_OPTION = {"aspect_update_rate": 0.5, "appearance_blur": 1.0, "max_size_change": 1.05, "lost_score": 0.3,
                "found_score": 0.5, "lost_frames": 2}


@pytest.mark.parametrize("name,overrides", [("stored", {}), ("every_option", EVERY_OPTION)])
def test_the_bundled_settings_give_the_boxes_of_the_flat_tracker(name, overrides):
    """Boxes, scores and states of the bundled model on a synthetic night flight, recorded with the tracker
    before its stages (one flat TrackerConfig; commit c84cf0a, torch fp32, one thread): the same without
    re-detection and with the peak score's state, which is what that tracker had."""
    from dptracker_core.assets import bundled_checkpoint
    from dptracker_core.synthetic import NightSequence, NightSequenceConfig

    expected = np.loadtxt(pathlib.Path(__file__).with_name("data") / "bundled_settings" / f"night_{name}.txt",
                          delimiter=",")
    sequence = NightSequence(NightSequenceConfig(width=320, height=240, num_frames=len(expected), seed=3))
    settings = with_redetection(stored_tracker_settings(bundled_checkpoint("t"), **overrides), False)
    settings = dataclasses.replace(settings, confidence=dataclasses.replace(
        PEAK_SCORE_STATE, **{name: overrides[name] for name in ("lost_score", "found_score", "lost_frames")
                             if name in overrides}))
    tracker = Tracker.from_checkpoint(bundled_checkpoint("t"), backend="torch", settings=settings)
    init_box = [float(v) for v in sequence.boxes[0]]
    tracker.initialize(sequence.frame(0), init_box)
    rows = [[*init_box, 0.0, TrackState.TRACKING]]
    for index in range(1, len(expected)):
        result = tracker.track(sequence.frame(index))
        rows.append([*result.box, result.score, result.state])
    rows = np.array(rows, dtype=np.float64)
    np.testing.assert_allclose(rows[:, :5], expected[:, :5], rtol=0, atol=1e-3)
    np.testing.assert_array_equal(rows[:, 5], expected[:, 5])


class _Recording(Stage):
    """Changes nothing; notes each call in ``calls``, shared by every stage of a tracker."""

    def __init__(self, name, calls):
        self.name, self.calls = name, calls

    def start(self, image, box):
        self.calls.append((self.name, "start", tuple(box)))

    def adjust_window(self, window, search):
        self.calls.append((self.name, "adjust_window", tuple(search.previous)))
        return window

    def adjust_box(self, box, search):
        self.calls.append((self.name, "adjust_box", tuple(search.previous)))
        return box

    def constrain_box(self, box, search):
        self.calls.append((self.name, "constrain_box", tuple(search.previous)))
        return box


@dataclasses.dataclass(frozen=True)
class _RecordingConfig:
    name: str
    calls: list = dataclasses.field(compare=False)

    def new_stage(self):
        return _Recording(self.name, self.calls)


def test_track_calls_each_stage_once_per_hook_in_order(reference_frames, reference_init_box):
    model, calls = reference_model("t"), []
    stages = (_RecordingConfig("first", calls), _RecordingConfig("second", calls))
    tracker = Tracker(model, settings=TrackerSettings(stages=stages))
    staged = run_sequence(tracker, reference_frames[:4], reference_init_box)
    np.testing.assert_array_equal(staged, run_sequence(Tracker(model), reference_frames[:4], reference_init_box))
    start = tuple(reference_init_box)
    assert calls[:2] == [("first", "start", start), ("second", "start", start)]
    hooks = ("adjust_window", "adjust_box", "constrain_box")
    for frame, previous in enumerate(staged[:-1]):
        expected = [(name, hook, tuple(previous)) for hook in hooks for name in ("first", "second")]
        assert calls[2 + 6 * frame:8 + 6 * frame] == expected
    assert len(calls) == 2 + 6 * (len(staged) - 1)


@pytest.mark.parametrize("make,reason", [
    (lambda: SizeUpdateConfig(), "changes nothing: leave the stage out"),
    (lambda: SizeUpdateConfig(rate=1.0, aspect_rate=1.0, max_change=None), "changes nothing"),
    (lambda: AppearanceConfig(weight=0.0), "leave the stage out"),
    (lambda: AppearanceConfig(weight=3.0, scale_min_match=0.5), "need scale_step > 0"),
    (lambda: AppearanceConfig(weight=3.0, centre_rate=1.0), "need scale_step > 0"),
    (lambda: AppearanceConfig(weight=3.0, scale_step=0.03, centre_min_match=0.7), "needs centre_rate > 0"),
])
def test_stage_settings_that_would_change_nothing_are_refused(make, reason):
    with pytest.raises(ValueError, match=reason.replace("(", r"\(")):
        make()


def test_the_shipped_checkpoints_flat_settings_load_as_the_stages():
    from dptracker_core.assets import bundled_checkpoint
    from dptracker_core.model import read_checkpoint

    assert read_checkpoint(bundled_checkpoint("t"))["tracker"] == BUNDLED_FLAT
    bundled = TrackerSettings(confidence=BUNDLED_CONFIDENCE, stages=BUNDLED_STAGES)
    assert stored_tracker_settings(bundled_checkpoint("t")) == bundled
    assert tracker_settings_from_flat(BUNDLED_FLAT) == bundled
    # The evaluation's size study: the network's size every frame, the bound kept.
    assert tracker_settings_from_flat({**BUNDLED_FLAT, "size_update_rate": 1.0}).stages == (
        SizeUpdateConfig(max_change=2.0), *BUNDLED_STAGES[1:])
    assert tracker_settings_from_flat({"search_factor": 5.0, "lost_frames": 7}) == TrackerSettings(
        TrackerConfig(search_factor=5.0), ConfidenceConfig(lost_frames=7))


REMOVED_OFF = {"recovery": False, "recovery_factor": 2.0, "scale_penalty": 0.0, "size_rate_by_score": False,
               "window_power": 1.0, "template_update_interval": 0, "template_update_score": 0.5,
               "appearance_learning_rate": 0.0, "appearance_scale_margin": 0.0, "appearance_max_score": 1.0}
REMOVED_ON = {"recovery": True, "recovery_factor": 1.5, "scale_penalty": 0.5, "size_rate_by_score": True,
              "window_power": 2.0, "template_update_interval": 5, "template_update_score": 0.6,
              "appearance_learning_rate": 0.02, "appearance_scale_margin": 0.01, "appearance_max_score": 0.5}


def test_removed_options_load_only_where_they_change_nothing():
    assert set(REMOVED_OFF) == set(REMOVED_ON) == set(REMOVED_OPTIONS)
    bundled = tracker_settings_from_flat(BUNDLED_FLAT)
    assert tracker_settings_from_flat({**BUNDLED_FLAT, **REMOVED_OFF}) == bundled
    # Without their switch on, the flat config ignored them.
    assert tracker_settings_from_flat({"recovery_factor": 1.5, "template_update_score": 0.9,
                                       "appearance_max_score": 0.5}) == TrackerSettings()
    with_switches = {**BUNDLED_FLAT, "recovery": True, "template_update_interval": 5}
    for name, value in REMOVED_ON.items():
        with pytest.raises(ValueError, match=f"removed options set where .*{name}={value!r}"):
            tracker_settings_from_flat({**with_switches, name: value})
    with pytest.raises(ValueError, match=r"would change the boxes: recovery=True, window_power=2.0 \(they were"):
        tracker_settings_from_flat({"recovery": True, "window_power": 2.0})
    with pytest.raises(ValueError, match="unknown tracker settings size_rate"):
        tracker_settings_from_flat({"size_rate": 0.5})


def test_flat_stage_options_that_changed_nothing_are_left_out():
    assert tracker_settings_from_flat({"appearance_scale_step": 0.03, "appearance_blur": 1.0}) == TrackerSettings()
    assert tracker_settings_from_flat({"appearance_weight": 3.0, "appearance_centre_rate": 1.0,
                                       "appearance_scale_min_match": 0.5}).stages == (AppearanceConfig(weight=3.0),)
    assert tracker_settings_from_flat({"size_update_rate": 1.0, "max_size_change": 0.0}) == TrackerSettings()
    with pytest.raises(ValueError, match="Appearance weight must be in"):
        tracker_settings_from_flat({"appearance_weight": -1.0})


def test_the_core_config_holds_only_the_official_procedures_fields():
    """Crop factors and sizes and the clip margin: everything else is a stage's, or the confidence state's."""
    import dataclasses

    from dptracker_core.tracker.tracker import TrackerConfig

    assert {f.name for f in dataclasses.fields(TrackerConfig)} == {
        "template_factor", "template_size", "search_factor", "search_size", "clip_margin"}


def test_the_previous_bundled_files_flat_settings_load_as_the_stages():
    """The settings stored in the bundled file before this one (the real-scene model, commit 3639cbd)."""
    previous = {"size_update_rate": 0.1, "appearance_weight": 3.0}
    assert tracker_settings_from_flat(previous) == TrackerSettings(
        stages=(SizeUpdateConfig(rate=0.1), AppearanceConfig(weight=3.0)))
