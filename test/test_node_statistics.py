"""The node's per-track statistics and ground-truth matching (no DDS)."""
import math

import pytest

from dptracker_ros.statistics import GroundTruthMatcher, Prediction, TrackStatistics, box_error


def test_box_error_is_centre_distance_and_iou():
    error = box_error((10, 10, 20, 20), (13, 14, 20, 20), cle_threshold=20)
    assert error.cle == pytest.approx(5.0)
    assert error.iou == pytest.approx((17 * 16) / (2 * 400 - 17 * 16))
    assert error.success
    assert not box_error((0, 0, 10, 10), (30, 0, 10, 10), cle_threshold=20).success
    assert box_error((0, 0, 10, 10), (20, 0, 10, 10), cle_threshold=20).success   # <= threshold


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_counters_timing_and_track_errors():
    clock = FakeClock()
    stats = TrackStatistics(window=10, clock=clock)
    stats.frame_received(replaced_unprocessed=False)
    stats.frame_received(replaced_unprocessed=True)
    stats.frame_rejected()
    for latency_ms in range(1, 21):   # window keeps the last 10: 11..20 ms
        clock.now += 0.1
        stats.frame_processed(latency_ms / 1e3, 0.005, 0.8, waited_s=0.002,
                              stages={"decode": 0.001, "network": latency_ms / 1e4})
    stats.start_track()
    stats.error_measured(box_error((0, 0, 10, 10), (3, 4, 10, 10), 20))
    stats.error_measured(box_error((0, 0, 10, 10), (30, 40, 10, 10), 20))
    summary = stats.summary()
    assert (summary["frames_received"], summary["frames_dropped"], summary["frames_rejected"],
            summary["frames_processed"]) == (2, 1, 1, 20)
    assert summary["fps"] == pytest.approx(10.0)
    assert summary["latency_median_ms"] == pytest.approx(15.5)
    assert summary["latency_p95_ms"] == pytest.approx(19.55)
    assert summary["inference_median_ms"] == pytest.approx(5.0)
    assert summary["queue_wait_median_ms"] == pytest.approx(2.0)
    assert summary["ros_overhead_median_ms"] == pytest.approx(15.5 - 2 - 5)
    assert summary["decode_median_ms"] == pytest.approx(1.0) and summary["network_median_ms"] == pytest.approx(1.55)
    assert summary["cle_mean_px"] == pytest.approx(27.5) and summary["success_rate"] == 0.5
    clock.now += 5
    assert stats.fps() == 0.0   # nothing processed lately
    stats.start_track()
    assert math.isnan(stats.summary()["cle_mean_px"])


def test_matcher_pairs_by_stamp_in_either_order_and_is_bounded():
    matcher = GroundTruthMatcher(capacity=2)
    prediction = Prediction(1, (0, 0, 5, 5), header=None)
    assert matcher.add_ground_truth(10, (1, 1, 5, 5)) is None
    assert matcher.add_prediction(10, prediction) == (prediction, (1, 1, 5, 5))
    assert matcher.add_prediction(20, prediction) is None
    assert matcher.add_ground_truth(20, (2, 2, 5, 5)) == (prediction, (2, 2, 5, 5))
    for stamp in (30, 40, 50):
        matcher.add_ground_truth(stamp, (0, 0, 1, 1))
    assert matcher.add_prediction(30, prediction) is None   # evicted
    assert matcher.add_prediction(50, prediction) == (prediction, (0, 0, 1, 1))
