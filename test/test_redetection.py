"""The on-target confidence, the LOST / TRACKING state it drives, and re-detection while LOST.

The network is replaced by a backend that always finds the target at the centre of its search crop
(at the size searched for), so that what is tested is the tracker's logic: where it searches, which
boxes it takes, and its state. The confidence is the template match at the box alone.
"""
import math

import numpy as np
import pytest
import torch

from dptracker_core.model.head import HeadPeak
from dptracker_core.tracker import (
    FEATURE_NAMES,
    ConfidenceConfig,
    OnTargetModel,
    RedetectionConfig,
    Tracker,
    TrackerSettings,
    TrackState,
    tracker_settings_from_flat,
    with_redetection,
)
from dptracker_core.tracker.confidence import TargetEvidence, score_map_evidence

SIZE = 40
START = (100, 100)
RETURN = (470, 330)


class CentreBackend:
    """Finds a square target at the centre of every search crop, scoring 0.5."""

    name, precision = "centre", "fp32"

    def ce_template_mask(self):
        return None

    def encode_template(self, template):
        return template

    def predict(self, template, search, ce_template_mask, window):
        score_map = torch.zeros(1, 1, 16, 16)
        score_map[0, 0, 8, 8] = 0.5
        # A square box of the searched size: its side is a quarter of the crop's (search factor 4).
        return HeadPeak(score_map, torch.tensor([[0.5, 0.5, 0.25, 0.25]]))


def template_match_only() -> ConfidenceConfig:
    weights = [0.0] * len(FEATURE_NAMES)
    weights[FEATURE_NAMES.index("template_match")] = 10.0
    return ConfidenceConfig(lost_score=0.25, found_score=0.4, lost_frames=3, on_target=OnTargetModel(weights, -5.0))


def target_texture(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cells = rng.integers(0, 256, (5, 5, 3), dtype=np.uint8)
    return np.kron(cells, np.ones((SIZE // 5, SIZE // 5, 1), np.uint8))


def frame(target_at=None, look_alike_at=None) -> np.ndarray:
    image = np.full((480, 640, 3), 90, np.uint8)
    for place, seed in ((target_at, 1), (look_alike_at, 2)):
        if place is not None:
            image[place[1]:place[1] + SIZE, place[0]:place[0] + SIZE] = target_texture(seed)
    return image


def run(settings: TrackerSettings, frames):
    tracker = Tracker(backend=CentreBackend(), settings=settings)
    tracker.initialize(frame(START), (*START, SIZE, SIZE))
    return [tracker.track(image) for image in frames]


def absence_then_return(look_alike_at=None):
    return [frame(START)] * 3 + [frame(None, look_alike_at)] * 6 + [frame(RETURN, look_alike_at)] * 8


def centre(box):
    return box[0] + box[2] / 2, box[1] + box[3] / 2


def test_the_track_turns_lost_without_its_target_and_re_detection_finds_it_elsewhere():
    settings = TrackerSettings(confidence=template_match_only(), stages=(RedetectionConfig(),))
    results = run(settings, absence_then_return())
    states = [r.state for r in results]
    assert states[:3] == [TrackState.TRACKING] * 3
    assert TrackState.LOST in states[3:9]
    assert all(r.searching == (r.state == TrackState.LOST) for r in results)
    back = next(i for i in range(9, len(results)) if results[i].state == TrackState.TRACKING)
    assert back - 9 <= 4, states   # within 4 frames of the target's return
    x, y = centre(results[back].box)
    assert math.hypot(x - RETURN[0] - SIZE / 2, y - RETURN[1] - SIZE / 2) < 3
    assert results[back].confidence > 0.9
    assert all(r.state == TrackState.TRACKING for r in results[back:])


def test_without_re_detection_the_lost_track_stays_where_it_was():
    results = run(TrackerSettings(confidence=template_match_only()), absence_then_return())
    assert results[-1].state == TrackState.LOST and not results[-1].searching
    assert centre(results[-1].box) == pytest.approx((START[0] + SIZE / 2, START[1] + SIZE / 2))


def test_a_candidate_that_does_not_look_like_the_target_is_never_taken():
    settings = TrackerSettings(confidence=template_match_only(), stages=(RedetectionConfig(),))
    away = (400, 60)
    results = run(settings, [frame(START)] * 3 + [frame(None, away)] * 30)
    assert all(r.state == TrackState.LOST for r in results[-20:])
    assert all(centre(r.box) == pytest.approx((START[0] + SIZE / 2, START[1] + SIZE / 2)) for r in results[-20:])


def test_the_whole_frame_is_searched_over_several_frames_when_nothing_matches():
    stage = RedetectionConfig(every=1).new_stage()
    image = frame(START)
    stage.start(image, (*START, SIZE, SIZE))
    blank = frame()
    # 128 px apart (80 % of a 160 px crop): 5 x 4 cells, of which the search around the box covers one.
    searched = [stage.choose_search(blank, (*START, SIZE, SIZE), True, 0.0) for _ in range(19)]
    centres = [tuple(round(v) for v in centre(box)) for box in searched]
    assert len(set(centres)) == 19   # a new grid crop each frame
    assert (64, 64) not in centres and (64, 192) in centres and (576, 448) in centres


def test_a_rejected_place_is_not_tried_again_for_retry_frames():
    stage = RedetectionConfig(every=1, retry_frames=5).new_stage()
    stage.start(frame(START), (*START, SIZE, SIZE))
    image = frame(RETURN)
    first = stage.choose_search(image, (*START, SIZE, SIZE), True, 0.0)
    assert math.dist(centre(first), (RETURN[0] + SIZE / 2, RETURN[1] + SIZE / 2)) < 8
    stage.verified(first, 0.0, 0.4)
    following = [centre(stage.choose_search(image, (*START, SIZE, SIZE), True, 0.0)) for _ in range(6)]
    assert all(math.dist(c, centre(first)) > SIZE for c in following[:5])
    assert math.dist(following[-1], centre(first)) < 8   # tried again once retry_frames have passed


def test_a_candidate_is_taken_only_when_it_passes_twice_and_the_box_stays_until_then():
    stage = RedetectionConfig(every=1).new_stage()
    stage.start(frame(START), (*START, SIZE, SIZE))
    image, last = frame(RETURN), (*START, SIZE, SIZE)
    candidate = stage.choose_search(image, last, True, 0.0)
    found = [RETURN[0] + 1.0, RETURN[1], SIZE, SIZE]
    assert not stage.verified(found, 0.9, 0.7)   # the first pass: not taken yet
    assert stage.choose_search(image, last, True, 0.0) == found   # the second searches around its box
    assert stage.verified(found, 0.8, 0.7)
    # A look-alike that passes once and fails the second pass: never taken, and not tried again soon.
    assert stage.choose_search(image, last, True, 0.0) == pytest.approx(candidate)
    assert not stage.verified(found, 0.9, 0.7)
    stage.choose_search(image, last, True, 0.0)
    assert not stage.verified(found, 0.3, 0.7)
    assert math.dist(centre(stage.choose_search(image, last, True, 0.0)), centre(candidate)) > SIZE


def test_a_look_alike_that_passes_once_does_not_pull_the_box_away():
    confidence = template_match_only()
    look_alike = RETURN
    tracker = Tracker(backend=CentreBackend(), settings=TrackerSettings(confidence=confidence,
                                                                        stages=(RedetectionConfig(every=1),)))
    tracker.initialize(frame(START), (*START, SIZE, SIZE))
    stage = tracker.stages[0]
    for _ in range(4):   # the target gone: LOST at the start box
        tracker.track(frame(None, None))
    assert tracker.track_state == TrackState.LOST
    # The look-alike passes its first verification (the target's own texture, there for one frame)...
    first = tracker.track(frame(RETURN))
    assert stage._passed is not None and first.state == TrackState.LOST
    assert centre(first.box) == pytest.approx((START[0] + SIZE / 2, START[1] + SIZE / 2))
    # ...and then looks like something else: the box never went there.
    second = tracker.track(frame(None, look_alike))
    assert second.state == TrackState.LOST
    assert centre(second.box) == pytest.approx((START[0] + SIZE / 2, START[1] + SIZE / 2))


def test_a_lost_track_that_still_half_sees_its_target_searches_only_around_its_box():
    stage = RedetectionConfig(every=1, search_below=0.25).new_stage()
    stage.start(frame(START), (*START, SIZE, SIZE))
    image, last = frame(RETURN), (*START, SIZE, SIZE)
    assert stage.choose_search(image, last, True, 0.3) is None   # between the gate and LOST: around the box
    candidate = stage.choose_search(image, last, True, 0.2)
    assert math.dist(centre(candidate), (RETURN[0] + SIZE / 2, RETURN[1] + SIZE / 2)) < 8
    with pytest.raises(ValueError, match="search_below"):
        RedetectionConfig(search_below=1.5)


def test_candidates_keep_the_size_the_box_had_before_the_frame_edge_cut_it():
    stage = RedetectionConfig(every=1, scales=(1.0,)).new_stage()
    stage.start(frame(START), (*START, SIZE, SIZE))
    blank = frame()
    stage.choose_search(blank, (*START, SIZE, SIZE), False, 1.0)
    stage.choose_search(blank, (0.0, 100.0, SIZE / 4, SIZE), False, 1.0)   # at the left edge, cut to a quarter
    searched = stage.choose_search(blank, (0.0, 100.0, SIZE / 4, SIZE), True, 0.0)
    assert searched[2:] == pytest.approx((SIZE, SIZE))
    stage.choose_search(blank, (200.0, 100.0, SIZE / 2, SIZE), False, 1.0)   # inside the frame: taken
    stage.choose_search(blank, (200.0, 100.0, SIZE / 2, SIZE), False, 1.0)
    assert stage.choose_search(blank, (200.0, 100.0, SIZE / 2, SIZE), True, 0.0)[2:] == pytest.approx((SIZE / 2, SIZE))


def test_redetection_settings_are_flat_names_and_can_be_turned_on_and_off():
    settings = tracker_settings_from_flat({"redetection": True, "redetection_every": 3})
    assert settings.stages == (RedetectionConfig(every=3),)
    assert with_redetection(settings, False).stages == ()
    assert with_redetection(with_redetection(settings, False), True).stages == (RedetectionConfig(),)
    assert with_redetection(settings, True) == settings
    with pytest.raises(ValueError, match="without redetection=true"):
        tracker_settings_from_flat({"redetection_every": 3})
    with pytest.raises(ValueError, match="go together"):
        tracker_settings_from_flat({"on_target_weights": [0.0] * len(FEATURE_NAMES)})
    with pytest.raises(ValueError, match="weights"):
        tracker_settings_from_flat({"on_target_weights": [1.0], "on_target_bias": 0.0})


def test_the_evidence_tells_the_target_from_a_flat_place_and_a_look_alike():
    image = frame(START, (400, 60))
    evidence = TargetEvidence(image, (*START, SIZE, SIZE), "rgb")
    score_map, window = torch.rand(1, 1, 16, 16), torch.ones(1, 1, 16, 16)
    box = (*START, SIZE, SIZE)
    on, off, other = (evidence.features(image, "rgb", box, b, score_map, window) for b in
                      (box, (300, 300, SIZE, SIZE), (400, 60, SIZE, SIZE)))
    match = FEATURE_NAMES.index("template_match")
    assert on[match] == pytest.approx(1.0) and off[match] == 0.0 and abs(other[match]) < 0.5
    jump = FEATURE_NAMES.index("jump")
    assert on[jump] == 0.0 and off[jump] == pytest.approx(math.hypot(200, 200) / SIZE)
    peak, raw_peak, rival = score_map_evidence(score_map, window)
    assert peak == raw_peak == pytest.approx(float(score_map.max())) and 0.0 <= rival <= 1.0



def test_the_logistic_fit_recovers_the_model_that_drew_the_labels():
    from dptracker_core.eval.fit_confidence import fit_logistic

    rng = np.random.default_rng(3)
    features = rng.normal(size=(20000, 3)) * [1.0, 0.2, 5.0] + [0.0, 1.0, -2.0]
    weights, bias = np.array([2.0, -4.0, 0.3]), 0.5
    labels = rng.random(20000) < 1.0 / (1.0 + np.exp(-(features @ weights + bias)))
    fitted, fitted_bias = fit_logistic(features, labels.astype(float), np.ones(20000))
    assert fitted == pytest.approx(weights, rel=0.1) and fitted_bias == pytest.approx(bias, abs=0.3)
