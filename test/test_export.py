"""Exported graphs (onnxruntime, OpenVINO) give the torch tracker's boxes."""
import numpy as np
import onnx
import pytest

from dptracker_core.export.cli import main as export_main
from dptracker_core.model import save_checkpoint
from dptracker_core.tracker import Tracker
from dptracker_core.tracker.registry import create_backend

from reference_data import reference_model, run_sequence

pytestmark = pytest.mark.slow   # exports four graphs (about 75 s)


@pytest.fixture(scope="module", params=["t", "b"])
def exported(request, tmp_path_factory):
    variant = request.param
    model = reference_model(variant)
    checkpoint = tmp_path_factory.mktemp("ckpt") / "model.pth.tar"
    save_checkpoint(checkpoint, model)
    out = tmp_path_factory.mktemp(f"export_{variant}")
    assert export_main(["--checkpoint", str(checkpoint), "--variant", variant, "--out", str(out)]) == 0
    return variant, model, out


def test_t_gates_are_graph_conditionals(exported):
    variant, _, out = exported
    ops = [node.op_type for node in onnx.load(out / "onnx" / "search.onnx").graph.node]
    assert ops.count("If") == (10 if variant == "t" else 0)
    if variant == "b":
        assert "ScatterElements" in ops  # the pruned tokens go back to their places


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_fp32_backends_match_torch(exported, backend, reference_frames, reference_init_box):
    variant, model, out = exported
    reference_frames = reference_frames if variant == "t" else reference_frames[:6]
    expected = run_sequence(Tracker(model), reference_frames, reference_init_box)
    tracker = Tracker(backend=create_backend(backend, model, cache_dir=out))
    np.testing.assert_allclose(run_sequence(tracker, reference_frames, reference_init_box), expected, rtol=0, atol=1e-2)
