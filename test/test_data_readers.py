"""Each training-set reader on a tiny fixture in the dataset's real on-disk layout."""
import json
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from dptracker_core.data.datasets import (
    Bdd100k,
    Coco,
    DatasetError,
    ExDark,
    Got10k,
    LaSOT,
    Shift,
    SyntheticNightDataset,
    TrackingNet,
)
from dptracker_core.data.registry import build_dataset
from dptracker_core.synthetic import NightSequenceConfig

BOXES = np.array([[10, 12, 20, 16], [11, 12, 20, 16], [0, 0, 0, 0], [13, 14, 18, 15]], np.float32)


def write_image(path: Path, value: int, size=(48, 64)) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    image = np.zeros((*size, 3), np.uint8)
    image[..., 0] = value   # red in RGB: tells frames apart and checks the BGR -> RGB conversion
    assert cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def write_boxes(path: Path, boxes=BOXES) -> None:
    path.write_text("".join(",".join(f"{v:g}" for v in box) + "\n" for box in boxes))


def red(frame: np.ndarray) -> float:
    return float(frame[..., 0].mean())


def test_got10k_reads_boxes_absence_and_cover(tmp_path):
    root = tmp_path / "train"
    sequence = root / "GOT-10k_Train_000001"
    for k in range(len(BOXES)):
        write_image(sequence / f"{k + 1:08d}.jpg", 40 * (k + 1))
    write_boxes(sequence / "groundtruth.txt")
    (sequence / "absence.label").write_text("0\n1\n0\n0\n")
    (sequence / "cover.label").write_text("8\n8\n0\n4\n")
    (sequence / "meta_info.ini").write_text("[METAINFO]\nurl: https://example.org/v\nobject_class: ship\n"
                                            "motion_class: sailing\nmajor_class: vessel\n")
    (root / "list.txt").write_text("GOT-10k_Train_000001\n")
    dataset = Got10k(root)
    assert dataset.sequence_names() == ["GOT-10k_Train_000001"] and dataset.is_video
    info = dataset.sequence_info(0)
    np.testing.assert_array_equal(info.boxes, BOXES)
    assert info.visible.tolist() == [True, False, False, True]   # absent, then cover 0 and empty box
    assert dataset.visible_ratio(0).tolist() == [1.0, 1.0, 0.0, 0.5]
    assert dataset.object_class(0) == "ship"
    frames, boxes, visible = dataset.get_frames(0, [0, 3])
    assert frames[0].shape == (48, 64, 3) and red(frames[0]) == pytest.approx(40, abs=2)
    assert red(frames[1]) == pytest.approx(160, abs=2)
    np.testing.assert_array_equal(boxes, BOXES[[0, 3]])
    assert visible.tolist() == [True, True]


def test_got10k_errors_name_the_path(tmp_path):
    with pytest.raises(DatasetError, match=str(tmp_path / "nowhere")):
        Got10k(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="list.txt"):
        Got10k(tmp_path)
    (tmp_path / "list.txt").write_text("GOT-10k_Train_000009\n")
    with pytest.raises(DatasetError, match="GOT-10k_Train_000009"):
        Got10k(tmp_path)


def write_lasot_sequence(root: Path, full_occlusion: str, out_of_view: str) -> Path:
    sequence = root / "airplane" / "airplane-1"
    for k in range(len(BOXES)):
        write_image(sequence / "img" / f"{k + 1:08d}.jpg", 50 * (k + 1))
    write_boxes(sequence / "groundtruth.txt")
    (sequence / "full_occlusion.txt").write_text(full_occlusion)
    (sequence / "out_of_view.txt").write_text(out_of_view)
    return sequence


def test_lasot_reads_occlusion_and_out_of_view(tmp_path):
    sequence = write_lasot_sequence(tmp_path, "0,0,0,1", "0,1,0,0")
    dataset = LaSOT(tmp_path)
    assert dataset.sequence_names() == ["airplane-1"]
    assert dataset.sequence_info(0).visible.tolist() == [True, False, False, False]
    frames, boxes, _ = dataset.get_frames(0, [1])
    assert red(frames[0]) == pytest.approx(100, abs=2)
    np.testing.assert_array_equal(boxes, BOXES[1:2])
    (sequence / "out_of_view.txt").write_text("0,1,0")
    with pytest.raises(DatasetError, match="out_of_view.txt"):
        LaSOT(tmp_path).sequence_info(0)


def test_trackingnet_reads_chunks_with_zero_based_frames(tmp_path):
    chunk = tmp_path / "TRAIN_0"
    for k in range(len(BOXES)):
        write_image(chunk / "frames" / "video_a" / f"{k}.jpg", 30 * (k + 1))
    (chunk / "anno").mkdir()
    write_boxes(chunk / "anno" / "video_a.txt")
    dataset = TrackingNet(tmp_path)
    assert dataset.sequence_names() == ["TRAIN_0/video_a"]
    assert dataset.sequence_info(0).visible.tolist() == [True, True, False, True]
    frames, _, _ = dataset.get_frames(0, [0])
    assert red(frames[0]) == pytest.approx(30, abs=2)
    with pytest.raises(DatasetError, match="TRAIN_3"):
        TrackingNet(tmp_path, chunks=[0, 3])


def test_coco_gives_one_still_sequence_per_object_and_skips_crowd_and_tiny(tmp_path):
    write_image(tmp_path / "train2017" / "000000000001.jpg", 90)
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "instances_train2017.json").write_text(json.dumps({
        "images": [{"id": 1, "file_name": "000000000001.jpg", "width": 64, "height": 48}],
        "annotations": [{"id": 1, "image_id": 1, "bbox": [5, 6, 20, 10], "iscrowd": 0, "area": 200},
                        {"id": 2, "image_id": 1, "bbox": [0, 0, 40, 40], "iscrowd": 1, "area": 1600},
                        {"id": 3, "image_id": 1, "bbox": [1, 1, 3, 3], "iscrowd": 0, "area": 9}],
        "categories": [{"id": 1, "name": "person"}]}))
    dataset = Coco(tmp_path)
    assert len(dataset) == 1 and not dataset.is_video
    frames, boxes, visible = dataset.get_frames(0, [0, 0])
    assert len(frames) == 2 and red(frames[1]) == pytest.approx(90, abs=2) and visible.tolist() == [True, True]
    np.testing.assert_array_equal(boxes, [[5, 6, 20, 10], [5, 6, 20, 10]])
    with pytest.raises(DatasetError, match="instances_val2017.json"):
        Coco(tmp_path, split="val2017")


def test_exdark_parses_bbgt_files(tmp_path):
    write_image(tmp_path / "ExDark" / "Car" / "2015_00001.png", 70)
    write_image(tmp_path / "ExDark" / "Car" / "2015_00002.jpg", 80)   # no annotation: skipped
    annotation = tmp_path / "ExDark_Annno" / "Car" / "2015_00001.png.txt"
    annotation.parent.mkdir(parents=True)
    annotation.write_text("% bbGt version=3\nCar 4 5 30 20 0 0 0 0 0 0 0\nPeople 40 10 12 30 0 0 0 0 0 0 0\n")
    dataset = ExDark(tmp_path)
    assert len(dataset) == 2
    np.testing.assert_array_equal(dataset.sequence_info(1).boxes, [[40, 10, 12, 30]])
    assert red(dataset.get_frames(0, [0])[0][0]) == pytest.approx(70, abs=2)
    annotation.write_text("% bbGt version=3\nCar 4 five 30 20 0 0 0 0 0 0 0\n")
    with pytest.raises(DatasetError, match="2015_00001.png.txt"):
        ExDark(tmp_path)


def test_bdd100k_keeps_night_frames_only(tmp_path):
    write_image(tmp_path / "images" / "100k" / "train" / "night.jpg", 60)
    write_image(tmp_path / "images" / "100k" / "train" / "day.jpg", 200)
    labels = tmp_path / "labels" / "det_20" / "det_train.json"
    labels.parent.mkdir(parents=True)
    box = {"x1": 2.0, "y1": 3.0, "x2": 32.0, "y2": 23.0}
    labels.write_text(json.dumps([
        {"name": "night.jpg", "attributes": {"weather": "clear", "timeofday": "night", "scene": "city street"},
         "labels": [{"id": "1", "category": "car", "box2d": box}, {"id": "2", "category": "lane", "poly2d": []}]},
        {"name": "day.jpg", "attributes": {"timeofday": "daytime"}, "labels": [{"id": "3", "category": "car", "box2d": box}]},
    ]))
    dataset = Bdd100k(tmp_path)
    assert len(dataset) == 1
    frames, boxes, _ = dataset.get_frames(0, [0])
    np.testing.assert_array_equal(boxes, [[2, 3, 30, 20]])
    assert red(frames[0]) == pytest.approx(60, abs=2)


def test_shift_builds_night_tracks(tmp_path):
    base = tmp_path / "discrete" / "images" / "train" / "front"
    frames = []
    for index, timeofday in enumerate(["night", "night", "daytime"]):
        name = f"{index * 10:08d}_img_front.jpg"
        write_image(base / "img" / "0123-abcd" / name, 20 * (index + 1))
        frames.append({"name": name, "videoName": "0123-abcd", "frameIndex": index * 10,
                       "attributes": {"timeofday_coarse": timeofday, "weather_coarse": "clear"},
                       "labels": [{"id": "7", "category": "car",
                                   "box2d": {"x1": 1.0 + index, "y1": 2.0, "x2": 21.0 + index, "y2": 14.0}}]})
    (base / "det_2d.json").write_text(json.dumps({"frames": frames, "config": {}}))
    dataset = Shift(tmp_path)
    assert dataset.sequence_names() == ["0123-abcd/7"] and dataset.is_video
    info = dataset.sequence_info(0)
    np.testing.assert_array_equal(info.boxes, [[1, 2, 20, 12], [2, 2, 20, 12]])
    assert red(dataset.get_frames(0, [1])[0][0]) == pytest.approx(40, abs=2)


def test_synthetic_dataset_and_build_dataset_by_name(tmp_path):
    dataset = build_dataset("synthetic", num_sequences=3, seed=5,
                            sequence=NightSequenceConfig(width=160, height=120, num_frames=8))
    assert isinstance(dataset, SyntheticNightDataset) and len(dataset) == 3
    frames, boxes, visible = dataset.get_frames(2, [0, 7])
    assert frames[0].shape == (120, 160, 3) and boxes.shape == (2, 4) and visible.dtype == bool
    assert dataset.sequence_names()[2] == "synth_night_00007"
    with pytest.raises(DatasetError, match="unknown dataset"):
        build_dataset("imagenet", root=tmp_path)


def test_caches_belong_to_each_reader_and_travel_with_it(tmp_path):
    """Per-object caches (not lru_cache on methods): a second reader of the same folder reads the files
    again, and a pickled reader (as DataLoader workers receive it) keeps working."""
    sequence = write_lasot_sequence(tmp_path, "0,0,0,0", "0,0,0,0")
    first = LaSOT(tmp_path)
    assert first.sequence_info(0) is first.sequence_info(0)
    (sequence / "full_occlusion.txt").write_text("1,0,0,0")
    assert first.sequence_info(0).visible.tolist() == [True, True, False, True]   # cached
    assert LaSOT(tmp_path).sequence_info(0).visible.tolist() == [False, True, False, True]
    copy = pickle.loads(pickle.dumps(first))
    np.testing.assert_array_equal(copy.sequence_info(0).boxes, first.sequence_info(0).boxes)
    synthetic = SyntheticNightDataset(num_sequences=2, sequence=NightSequenceConfig(width=64, height=48, num_frames=2))
    assert synthetic.sequence(1) is synthetic.sequence(1)
    assert pickle.loads(pickle.dumps(synthetic)).sequence(1).frame(0).shape == (48, 64, 3)
