"""T's segmented export (the reduced paths' graphs): in fp32 the chain runs the eager model's blocks
and gives its boxes; int8 quantizes the gated blocks, never the stem, the gates or the head; bf16
compiles the stem and the blocks in bf16, the template, the gates and the head in fp32."""
import numpy as np
import openvino as ov
import pytest
import torch

from dptracker_core.export.calibration import calibration_pairs
from dptracker_core.export.segments import export_segments_onnx, export_segments_openvino, segment_precision
from dptracker_core.model import build_model
from dptracker_core.model.reference import reference_model, run_sequence
from dptracker_core.tracker import Tracker
from dptracker_core.tracker.backends import OpenVinoSegmentedBackend
from dptracker_core.tracker.paths import cpu_flags, has_native_bf16
from dptracker_core.tracker.registry import create_backend, graph_kind


@pytest.fixture(scope="module")
def segments(tmp_path_factory):
    model = reference_model("t")
    directory = tmp_path_factory.mktemp("segments")
    return model, export_segments_onnx(model, directory / "onnx"), directory


@pytest.fixture(scope="module")
def fp32_segments(segments):
    _, onnx_export, directory = segments
    return export_segments_openvino(onnx_export, directory / "fp32")


@pytest.mark.slow
def test_fp32_chain_runs_the_eager_blocks_and_gives_the_eager_boxes(segments, fp32_segments, reference_frames,
                                                                    reference_init_box):
    model, _, _ = segments
    backend = OpenVinoSegmentedBackend(fp32_segments)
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
        _, ran = backend._chain(backend.encode_template(template), search.numpy(), tracker.window.numpy())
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
    with pytest.raises(ValueError, match="bf16 compiles fp32 segments"):
        OpenVinoSegmentedBackend(exported, precision="bf16")
    tracker = Tracker(backend=OpenVinoSegmentedBackend(exported))
    assert tracker.path.precision == "int8"
    boxes = run_sequence(tracker, reference_frames[:6], reference_init_box)
    assert boxes.shape == (6, 4) and np.isfinite(boxes).all()


def _compiled_precision(segment) -> str:
    return segment.request.get_compiled_model().get_property("INFERENCE_PRECISION_HINT").to_string()


@pytest.mark.slow
def test_bf16_chain_runs_the_blocks_in_bf16_and_decides_in_fp32(segments, fp32_segments, reference_frames,
                                                                reference_init_box):
    backend = OpenVinoSegmentedBackend(fp32_segments, precision="bf16")
    assert backend.precision == "bf16"
    compiled = {"template": backend._template, **backend._chain.compiled}
    assert {name: segment_precision(name, "bf16") for name in compiled} == {
        "template": "fp32", "stem": "bf16", "gates": "fp32", "head": "fp32",
        **{f"block_{i}": "bf16" for i in fp32_segments.blocks}}
    # OpenVINO says what it compiled: bf16 where the CPU has it (else fp32), never for the fp32 segments.
    native = "bf16" if has_native_bf16(cpu_flags()) else "f32"
    for name, segment in compiled.items():
        expected = native if segment_precision(name, "bf16") == "bf16" else "f32"
        assert _compiled_precision(segment) == expected, name
    boxes = run_sequence(Tracker(backend=backend), reference_frames, reference_init_box)
    assert np.isfinite(boxes).all()
    if native == "f32":   # OpenVINO ran every segment in fp32: the fp32 chain's boxes
        fp32 = run_sequence(Tracker(backend=OpenVinoSegmentedBackend(fp32_segments)), reference_frames,
                            reference_init_box)
        np.testing.assert_allclose(boxes, fp32, rtol=0, atol=1e-3)


def test_bf16_of_a_gated_model_is_the_segment_chain():
    assert graph_kind("openvino", "bf16", build_model("t", mine=False)) == "openvino-segments"
    assert graph_kind("openvino", "bf16", build_model("b", mine=False)) == "openvino"
    assert graph_kind("openvino", "fp32", build_model("t", mine=False)) == "openvino"


def test_int8_is_refused_for_b_before_any_export(tmp_path):
    with pytest.raises(ValueError, match="gated models"):
        create_backend("openvino", build_model("b", mine=False), precision="int8", cache_dir=tmp_path)
    assert not any(tmp_path.iterdir())
