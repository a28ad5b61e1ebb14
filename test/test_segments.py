"""T's segmented export (the int8 path's graphs): in fp32 the chain runs the eager model's blocks
and gives its boxes; int8 quantizes the gated blocks, never the stem, the gates or the head."""
import numpy as np
import openvino as ov
import pytest
import torch

from dptracker_core.export.calibration import calibration_pairs
from dptracker_core.export.segments import export_segments_onnx, export_segments_openvino
from dptracker_core.model import build_model
from dptracker_core.tracker import Tracker
from dptracker_core.tracker.backends import OpenVinoSegmentedBackend
from dptracker_core.tracker.registry import create_backend

from reference_data import reference_model, run_sequence


@pytest.fixture(scope="module")
def segments(tmp_path_factory):
    model = reference_model("t")
    directory = tmp_path_factory.mktemp("segments")
    return model, export_segments_onnx(model, directory / "onnx"), directory


@pytest.mark.slow
def test_fp32_chain_runs_the_eager_blocks_and_gives_the_eager_boxes(segments, reference_frames, reference_init_box):
    model, onnx_export, directory = segments
    backend = OpenVinoSegmentedBackend(export_segments_openvino(onnx_export, directory / "fp32"))
    assert backend.precision == "fp32"
    expected = run_sequence(Tracker(model), reference_frames, reference_init_box)
    tracker = Tracker(backend=backend)
    np.testing.assert_allclose(run_sequence(tracker, reference_frames, reference_init_box), expected, rtol=0, atol=1e-2)
    # Frame by frame, the chain skips exactly the blocks the eager model skips.
    template = Tracker(model).network_input(np.asarray(reference_frames[0][:128, :128]))
    torch.manual_seed(0)
    searches = [torch.randn(1, 3, 256, 256) * scale for scale in (0.5, 1.0, 2.0)]
    patterns = set()
    for search in searches:
        with torch.inference_mode():
            eager = model.track(model.encode_template(template), search)["active_blocks"]
        _, ran = backend._chain(backend.encode_template(template), search.numpy())
        assert ran == eager
        patterns.add(tuple(eager))
    assert len(patterns) > 1 and all(len(p) < len(backend.exported.blocks) for p in patterns)


def _fake_quantize_count(path) -> int:
    return sum(op.get_type_name() == "FakeQuantize" for op in ov.Core().read_model(path).get_ops())


@pytest.mark.slow
def test_int8_quantizes_the_gated_blocks_only(segments, reference_frames, reference_init_box):
    _, onnx_export, directory = segments
    exported = export_segments_openvino(onnx_export, directory / "int8", calibration_pairs(2, 3))
    for name in (f"block_{i}" for i in exported.blocks):
        assert _fake_quantize_count(exported.path(name)) > 0, name
    for name in ("template", "stem", "gates", "head"):
        assert _fake_quantize_count(exported.path(name)) == 0, name
    tracker = Tracker(backend=OpenVinoSegmentedBackend(exported))
    assert tracker.path.precision == "int8"
    boxes = run_sequence(tracker, reference_frames[:6], reference_init_box)
    assert boxes.shape == (6, 4) and np.isfinite(boxes).all()


def test_int8_is_refused_for_b_before_any_export(tmp_path):
    with pytest.raises(ValueError, match="gated models"):
        create_backend("openvino", build_model("b", mine=False), precision="int8", cache_dir=tmp_path)
    assert not any(tmp_path.iterdir())
