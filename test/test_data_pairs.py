"""Pair sampling and processing (OSTrack's causal sampler and STARK processing)."""
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from dptracker_core.crop import IMAGENET_MEAN, IMAGENET_STD, sample_target
from dptracker_core.data.datasets import SequenceInfo, SyntheticNightDataset, TrackingDataset
from dptracker_core.data.pairs import (
    CropConfig,
    ProcessingConfig,
    SamplingConfig,
    TrackingPairDataset,
    crop_around,
    gaussian_heatmap,
    gaussian_radius,
    process_pair,
    sample_causal_pair,
    worker_seed,
)
from dptracker_core.synthetic import NightSequenceConfig
from dptracker_core.tracker import TrackerConfig

NO_RANDOM_AUGMENTATION = ProcessingConfig(
    template=CropConfig(factor=2.0, size=128, center_jitter=0.0, scale_jitter=0.0),
    search=CropConfig(factor=4.0, size=256, center_jitter=0.0, scale_jitter=0.0),
    grayscale_probability=0.0, brightness_jitter=0.0, flip_probability=0.0)


class StillImages(TrackingDataset):
    """One-frame sequences of a flat image whose red value identifies the dataset."""

    is_video = False

    def __init__(self, name: str, value: int):
        self.name, self.value = name, value

    def sequence_names(self):
        return ["a", "b"]

    def sequence_info(self, seq_id):
        return SequenceInfo(np.array([[20, 20, 24, 16]], np.float32), np.array([True]))

    def load_frame(self, seq_id, frame_id):
        image = np.zeros((64, 80, 3), np.uint8)
        image[..., 0] = self.value
        return image


def denormalize(image: torch.Tensor) -> np.ndarray:
    return (image.numpy().transpose(1, 2, 0) * np.array(IMAGENET_STD) + np.array(IMAGENET_MEAN)) * 255


def test_causal_pairs_are_visible_ordered_and_within_the_gap():
    visible = np.ones(400, bool)
    visible[50:60] = False
    rng = np.random.default_rng(0)
    for _ in range(200):
        template, search = sample_causal_pair(visible, 200, rng)
        assert visible[template] and visible[search] and template < search < template + 200
    sparse = np.zeros(400, bool)
    sparse[[3, 300]] = True   # no visible frame within 200 of frame 3: the gap grows until it finds one
    assert sample_causal_pair(sparse, 200, rng) == (3, 300)
    assert sample_causal_pair(np.array([True, False]), 200, rng) is None


def test_crop_maps_the_box_onto_the_target_and_pads_with_zeros():
    image = np.full((100, 120, 3), 40, np.uint8)
    image[30:50, 10:40] = 255   # target box x=10, y=30, w=30, h=20, near the left border
    box = np.array([10.0, 30.0, 30.0, 20.0])
    crop, origin, scale = crop_around(image, box, 4.0, 256)
    crop_size = np.ceil(np.sqrt(600) * 4)
    assert scale == pytest.approx(256 / crop_size)
    mapped = np.concatenate([(box[:2] - origin) * scale, box[2:] * scale])
    rows, cols = np.nonzero(crop[..., 0] > 150)
    assert cols.min() == pytest.approx(mapped[0], abs=1.5) and cols.max() + 1 == pytest.approx(mapped[0] + mapped[2], abs=1.5)
    assert rows.min() == pytest.approx(mapped[1], abs=1.5) and rows.max() + 1 == pytest.approx(mapped[1] + mapped[3], abs=1.5)
    assert (crop[:, : int(-origin[0] * scale) - 1] == 0).all()   # left of the image: zero padding


def test_training_crops_are_the_trackers_crops_of_the_same_box():
    """Training cuts the tracker's square: same factors and sizes by default, and for the same box the
    same corner and scale, with pixels equal up to interpolation rounding. The one difference is the
    official quirk at the right/bottom border: the tracker's crop drops the image's last column and row."""
    tracker = TrackerConfig()
    defaults = ProcessingConfig()
    assert (defaults.template.factor, defaults.template.size) == (tracker.template_factor, tracker.template_size)
    assert (defaults.search.factor, defaults.search.size) == (tracker.search_factor, tracker.search_size)
    rng = np.random.default_rng(4)
    image = cv2.GaussianBlur(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), (0, 0), 3)
    height, width = image.shape[:2]
    boxes = ([60.3, 40.7, 24.2, 18.9], [2.0, 3.0, 30.0, 20.0], [70.0, 50.0, 4.5, 6.2], [130.0, 95.0, 28.0, 24.0])
    for box in boxes:
        for factor, size in ((tracker.template_factor, tracker.template_size),
                             (tracker.search_factor, tracker.search_size)):
            official = sample_target(image, box, factor, size)
            crop, origin, scale = crop_around(image, np.array(box), factor, size)
            assert (official.x1, official.y1) == tuple(origin) and official.resize_factor == scale
            # Source position of each crop pixel (cv2.resize's grid); the last column/row is the quirk.
            source = (np.arange(size) + 0.5) / scale - 0.5
            away = ((source + origin[1] < height - 2)[:, None] & (source + origin[0] < width - 2)[None, :])
            difference = np.abs(official.patch.astype(int) - crop.astype(int))
            assert difference[away].max() <= 3, (box, factor)
            reaches_border = (official.x1 + official.crop_size > width) or (official.y1 + official.crop_size > height)
            assert (difference.max() > 3) == reaches_border, (box, factor)


def test_cornernet_radius_and_heatmap_match_hand_computation():
    # w = h = 4, overlap 0.7: r3 = (-11.2 + sqrt(11.2^2 + 4 * 2.8 * 4.8)) / 2 is the smallest root
    assert gaussian_radius(4, 4, 0.7) == pytest.approx((-11.2 + np.sqrt(11.2 ** 2 + 4 * 2.8 * 4.8)) / 2)
    heatmap = gaussian_heatmap(np.array([0.25, 0.25, 0.25, 0.25]), 16)   # 4x4 cells, centre (6, 6)
    sigma = 3 / 6   # radius 1 -> diameter 3
    assert heatmap[6, 6] == 1.0
    assert heatmap[6, 7] == pytest.approx(np.exp(-1 / (2 * sigma ** 2)))
    assert heatmap[7, 7] == pytest.approx(np.exp(-2 / (2 * sigma ** 2)))
    assert heatmap[6, 8] == 0 and (heatmap > 0).sum() == 9


def test_process_pair_without_jitter_centres_the_box_and_flip_mirrors_the_pair():
    rng = np.random.default_rng(1)
    image = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    boxes = np.array([[60.0, 40.0, 24.0, 18.0], [64.0, 44.0, 24.0, 18.0]])
    plain = process_pair([image, image], boxes, NO_RANDOM_AUGMENTATION, np.random.default_rng(2))
    flipped = process_pair([image, image], boxes, replace(NO_RANDOM_AUGMENTATION, flip_probability=1.0),
                           np.random.default_rng(2))
    assert plain["template_images"].shape == (3, 128, 128) and plain["search_images"].shape == (3, 256, 256)
    for role in ("template", "search"):
        x, y, w, h = plain[f"{role}_anno"].tolist()
        assert x + w / 2 == pytest.approx(0.5, abs=0.02) and y + h / 2 == pytest.approx(0.5, abs=0.02)
        mirrored = denormalize(flipped[f"{role}_images"])[:, ::-1]
        assert np.abs(mirrored - denormalize(plain[f"{role}_images"])).mean() < 12
    assert plain["heatmap"].shape == (16, 16)
    assert np.unravel_index(int(plain["heatmap"].argmax()), (16, 16)) == (8, 8)


def test_dataset_weights_choose_the_source():
    first, second = StillImages("first", 50), StillImages("second", 200)
    sampling = SamplingConfig(samples_per_epoch=6)
    only_second = TrackingPairDataset([first, second], weights=[0, 1], sampling=sampling,
                                      processing=NO_RANDOM_AUGMENTATION)
    for sample in only_second:
        assert denormalize(sample["template_images"])[64, 64, 0] == pytest.approx(200, abs=1)
    with pytest.raises(ValueError):
        TrackingPairDataset([first, second], weights=[1])


def test_pairs_from_synthetic_sequences_are_fixed_by_seed_epoch_and_index():
    synthetic = SyntheticNightDataset(num_sequences=4, seed=40, num_worlds=1,
                                      sequence=NightSequenceConfig(width=320, height=240, num_frames=40))
    pairs = TrackingPairDataset([synthetic], sampling=SamplingConfig(samples_per_epoch=4, max_gap=30), seed=3)
    later_first = pairs[2]
    sample = pairs[0]
    assert set(sample) == {"template_images", "template_anno", "search_images", "search_anno", "heatmap"}
    assert sample["search_images"].dtype == torch.float32 and sample["heatmap"].max() == 1.0
    x, y, w, h = sample["search_anno"].tolist()
    cell = np.unravel_index(int(sample["heatmap"].argmax()), (16, 16))
    assert cell == (round((y + h / 2) * 16), round((x + w / 2) * 16))
    assert torch.equal(pairs[2]["search_images"], later_first["search_images"])
    pairs.set_epoch(1)
    assert not torch.equal(pairs[0]["search_images"], sample["search_images"])
    assert worker_seed(7, rank=1, worker_id=2, num_workers=4) == 7 + 4 + 2
