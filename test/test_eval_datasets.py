"""Benchmark readers and attribute formats on tiny generated fixtures."""

import json

import numpy as np
import pytest

from dptracker_core.box_files import BoxFileError, read_boxes
from dptracker_core.eval.attributes import AttributeFileError
from dptracker_core.eval.datasets import DatasetError, read_benchmark

from fixtures.eval.synthetic_benchmark import drifting_boxes, write_box_file, write_frames, write_uav_benchmark


def test_uavdark135_layout(tmp_path):
    boxes = drifting_boxes(4)
    write_uav_benchmark(tmp_path, {"car1": boxes, "bike2": boxes[:3]}, digits=5)
    sequences = read_benchmark("UAVDark135", tmp_path)
    assert [s.name for s in sequences] == ["bike2", "car1"]
    car = sequences[1]
    assert [p.name for p in car.frame_paths] == ["00001.jpg", "00002.jpg", "00003.jpg", "00004.jpg"]
    np.testing.assert_array_equal(car.ground_truth, boxes)
    assert car.attributes == frozenset()


def test_darktrack2021_layout_with_tabs(tmp_path):
    boxes = drifting_boxes(3)
    write_uav_benchmark(tmp_path, {"person_1": boxes}, digits=6, delimiter="\t")
    (sequence,) = read_benchmark("DarkTrack2021", tmp_path)
    assert sequence.frame_paths[0].name == "000001.jpg"
    np.testing.assert_array_equal(sequence.ground_truth, boxes)


def test_nat2021_sequence_starting_at_a_later_frame(tmp_path):
    boxes = drifting_boxes(3)
    write_uav_benchmark(tmp_path, {"N02001": boxes}, digits=6, delimiter=" ", first_numbers={"N02001": 41})
    (sequence,) = read_benchmark("NAT2021-test", tmp_path)
    assert [p.name for p in sequence.frame_paths] == ["000041.jpg", "000042.jpg", "000043.jpg"]


def test_generic_folder_layout(tmp_path):
    boxes = drifting_boxes(3)
    write_frames(tmp_path / "walk", boxes, digits=4, suffix=".png")
    write_box_file(tmp_path / "walk" / "groundtruth_rect.txt", boxes)
    (sequence,) = read_benchmark("folder", tmp_path)
    assert sequence.name == "walk" and len(sequence) == 3


def test_mixed_delimiters_and_invalid_ground_truth(tmp_path):
    path = tmp_path / "anno.txt"
    path.write_text("1,2,3,4\n5\t6\t7\t8\n9 10 11 12\nNaN,NaN,NaN,NaN\n0,0,0,0\n\n")
    boxes = read_boxes(path)
    assert boxes.shape == (5, 4)
    np.testing.assert_array_equal(boxes[:3], [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]])
    assert np.all(np.isnan(boxes[3])) and np.all(boxes[4] == 0)


def test_malformed_box_line(tmp_path):
    path = tmp_path / "anno.txt"
    path.write_text("1,2,3\n")
    with pytest.raises(BoxFileError, match="anno.txt:1"):
        read_boxes(path)


def test_missing_frame_names_the_sequence(tmp_path):
    write_uav_benchmark(tmp_path, {"car3": drifting_boxes(4)}, digits=5)
    (tmp_path / "data_seq" / "car3" / "00002.jpg").unlink()
    with pytest.raises(DatasetError, match="sequence car3: missing frame 00002"):
        read_benchmark("UAVDark135", tmp_path)


def test_length_mismatch_names_the_sequence(tmp_path):
    write_uav_benchmark(tmp_path, {"car4": drifting_boxes(4)}, digits=5)
    write_box_file(tmp_path / "anno" / "car4.txt", drifting_boxes(5))
    with pytest.raises(DatasetError, match="sequence car4: 4 frames .* but 5 boxes"):
        read_benchmark("UAVDark135", tmp_path)


def test_wrong_digit_count_is_rejected(tmp_path):
    write_uav_benchmark(tmp_path, {"N01001": drifting_boxes(2)}, digits=5)
    with pytest.raises(DatasetError, match="sequence N01001: frame 00001.jpg is not named with 6 digits"):
        read_benchmark("NAT2021", tmp_path)


def test_selected_and_unknown_sequences(tmp_path):
    write_uav_benchmark(tmp_path, {"a": drifting_boxes(2), "b": drifting_boxes(2)}, digits=5)
    assert [s.name for s in read_benchmark("UAVDark135", tmp_path, ["b"])] == ["b"]
    with pytest.raises(DatasetError, match="no sequence c"):
        read_benchmark("UAVDark135", tmp_path, ["c"])


def test_attribute_vectors_with_names_file(tmp_path):
    write_uav_benchmark(tmp_path, {"a": drifting_boxes(2), "b": drifting_boxes(2)}, digits=5)
    att_dir = tmp_path / "anno" / "att"
    att_dir.mkdir()
    (att_dir / "attributes.txt").write_text("IV\nLAI\nSO\n")
    (att_dir / "a.txt").write_text("1,0,1\n")
    sequences = read_benchmark("UAVDark135", tmp_path)
    assert sequences[0].attributes == {"IV", "SO"}
    assert sequences[1].attributes == frozenset()  # no vector: no attributes


def test_eight_column_vectors_default_to_paper_order(tmp_path):
    write_uav_benchmark(tmp_path, {"a": drifting_boxes(2)}, digits=5)
    (tmp_path / "anno" / "att").mkdir()
    (tmp_path / "anno" / "att" / "a.txt").write_text("1 0 0 1 1 0 0 1")
    (sequence,) = read_benchmark("UAVDark135", tmp_path)
    assert sequence.attributes == {"ARC", "IV", "LAI", "VC"}


def test_unnamed_vectors_of_other_width_are_rejected(tmp_path):
    write_uav_benchmark(tmp_path, {"a": drifting_boxes(2)}, digits=5)
    (tmp_path / "anno" / "att").mkdir()
    (tmp_path / "anno" / "att" / "a.txt").write_text("1,0,0,1,1")
    with pytest.raises(AttributeFileError, match="5-column"):
        read_benchmark("UAVDark135", tmp_path)


def test_attribute_json(tmp_path):
    write_uav_benchmark(tmp_path, {"a": drifting_boxes(2), "b": drifting_boxes(2)}, digits=5)
    (tmp_path / "attributes.json").write_text(json.dumps({"a": ["CM", "PO"]}))
    assert [s.attributes for s in read_benchmark("UAVDark135", tmp_path)] == [{"CM", "PO"}, frozenset()]
    override = tmp_path / "other.json"
    override.write_text(json.dumps({"b": ["BC"]}))
    assert [s.attributes for s in read_benchmark("UAVDark135", tmp_path, attribute_file=override)] == [
        frozenset(), {"BC"}]
