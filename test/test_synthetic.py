"""The synthetic nighttime sequence generator."""
import cv2
import numpy as np
import pytest

from dptracker_core.synthetic import NightSequenceConfig, generate_sequence, write_uavdark_layout

SMALL = NightSequenceConfig(width=320, height=240, num_frames=24, seed=3, target_size=(16.0, 48.0))


@pytest.fixture(scope="module")
def sequence():
    return generate_sequence(SMALL)


def test_same_seed_gives_identical_bytes_and_other_seeds_differ(sequence):
    again = generate_sequence(SMALL)
    other = generate_sequence(NightSequenceConfig(**{**SMALL.__dict__, "seed": 4}))
    for i in (0, 11, 23):
        assert sequence.frame(i).tobytes() == again.frame(i).tobytes()
        assert not np.array_equal(sequence.frame(i), other.frame(i))
    np.testing.assert_array_equal(sequence.boxes, again.boxes)
    assert not np.array_equal(sequence.boxes, other.boxes)


def test_iteration_is_lazy_and_matches_random_access(sequence):
    frames = iter(sequence)
    assert not isinstance(frames, list)
    streamed = list(frames)
    assert len(streamed) == len(sequence) == SMALL.num_frames
    assert streamed[7].tobytes() == sequence.frame(7).tobytes()
    assert streamed[0].shape == (240, 320, 3) and streamed[0].dtype == np.uint8
    with pytest.raises(IndexError):
        sequence.frame(SMALL.num_frames)


def test_boxes_are_inside_the_image_and_tight_around_the_drawn_target(sequence):
    boxes = sequence.boxes
    assert boxes.shape == (SMALL.num_frames, 4)
    x, y, w, h = boxes.T
    assert (x >= 0).all() and (y >= 0).all()
    assert (x + w <= SMALL.width).all() and (y + h <= SMALL.height).all()
    for i in range(len(sequence)):
        rows, cols = np.nonzero(sequence.target_mask(i))
        mask_box = np.array([cols.min(), rows.min(), cols.max() + 1 - cols.min(), rows.max() + 1 - rows.min()])
        np.testing.assert_allclose(boxes[i], mask_box, atol=1.0)


def test_target_size_follows_the_config(sequence):
    longest = sequence.boxes[:, 2:].max(1)
    low, high = SMALL.target_size
    assert (longest > 0.8 * low).all() and (longest < 1.05 * high).all()
    assert ((0 <= sequence.visible) & (sequence.visible <= 1)).all()


def test_frames_are_dark_with_lit_regions():
    sequence = generate_sequence(NightSequenceConfig(num_frames=40, seed=11))
    for i in (0, 20, 39):
        frame = sequence.frame(i)
        assert 15 <= frame.mean() <= 45
        assert np.percentile(frame, 99.5) > 90   # street-light pools and car lights
        assert np.median(frame) < 40


def test_writes_the_uavdark135_layout(tmp_path, sequence):
    root = write_uavdark_layout(tmp_path / "uavdark", [sequence])
    frames = sorted((root / "data_seq" / sequence.name).iterdir())
    assert [p.name for p in frames[:2]] == ["00001.jpg", "00002.jpg"]
    assert len(frames) == SMALL.num_frames
    image = cv2.imread(str(frames[0]))
    assert image.shape == (240, 320, 3)
    def coarse(rgb):   # JPEG drops much of the sensor noise; compare 8x8 block means
        return cv2.resize(rgb, (40, 30), interpolation=cv2.INTER_AREA).astype(float)

    assert np.abs(coarse(cv2.cvtColor(image, cv2.COLOR_BGR2RGB)) - coarse(sequence.frame(0))).mean() < 2
    boxes = np.loadtxt(root / "anno" / f"{sequence.name}.txt", delimiter=",")
    np.testing.assert_allclose(boxes, sequence.boxes, atol=0.006)
