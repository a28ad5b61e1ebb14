"""Exported graphs (onnxruntime, OpenVINO) give the torch tracker's boxes."""
import dataclasses

import numpy as np
import onnx
import pytest
import torch

from dptracker_core.crop import sample_target
from dptracker_core.export.cli import main as export_main
from dptracker_core.model import save_checkpoint
from dptracker_core.model.reference import reference_model, run_sequence
from dptracker_core.tracker import PreparedBackend, Stage, Tracker, TrackerSettings
from dptracker_core.tracker.paths import InferencePath
from dptracker_core.tracker.registry import create_backend

pytestmark = pytest.mark.slow   # exports four graphs


def refuse_tracing(*args, **kwargs):
    raise AssertionError("traced: the shipped traced graphs do not fit this code; run tools/ship_traced_graphs.py")


@pytest.fixture(scope="module", params=["t", "b"])
def exported(request, tmp_path_factory):
    """The reference weights exported from an empty cache: T's and B's default graphs come from the
    package's shipped skeletons, without tracing; the tests below check their outputs."""
    variant = request.param
    model = reference_model(variant)
    checkpoint = tmp_path_factory.mktemp("ckpt") / "model.pth.tar"
    save_checkpoint(checkpoint, model)
    out = tmp_path_factory.mktemp(f"export_{variant}")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("DPTRACKER_CACHE", str(tmp_path_factory.mktemp("empty_cache")))
        patch.setattr(torch.onnx, "export", refuse_tracing)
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


class _FlatWindow(Stage):
    """The score map's own peak, without the Hann window."""

    def adjust_window(self, window, search):
        return torch.ones_like(window)


@dataclasses.dataclass(frozen=True)
class _FlatWindowConfig:
    def new_stage(self):
        return _FlatWindow()


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_the_window_is_a_graph_input(exported, backend, reference_frames, reference_init_box):
    """The search graph reads the box where the window it is given puts the peak, as torch does, so
    a stage's window needs no new export; and a flat window changes the track."""
    from dptracker_core.model.head import hann_window

    variant, model, out = exported
    graph, torch_backend = create_backend(backend, model, cache_dir=out), create_backend("torch", model)
    tracker = Tracker(model)
    template = tracker.network_input(sample_target(reference_frames[0], reference_init_box, 2.0, 128).patch)
    crop = tracker.network_input(sample_target(reference_frames[1], reference_init_box, 4.0, 256).patch)
    for cell in ((0, 0), (3, 12), (15, 15)):
        window = torch.full((1, 1, 16, 16), 1e-3)
        window[..., cell[0], cell[1]] = 1.0
        ours = graph.predict(graph.encode_template(template), crop, graph.ce_template_mask(), window)
        ref = torch_backend.predict(torch_backend.encode_template(template), crop, torch_backend.ce_template_mask(),
                                    window)
        np.testing.assert_allclose(ours.box.numpy(), ref.box.numpy(), rtol=0, atol=1e-4)
        centre = ours.box[0, :2].numpy() * 16   # the box's centre lies in (or next to) the chosen cell
        assert abs(centre[0] - cell[1] - 0.5) < 1.5 and abs(centre[1] - cell[0] - 0.5) < 1.5
    frames = reference_frames if variant == "t" else reference_frames[:6]
    flat = TrackerSettings(stages=(_FlatWindowConfig(),))
    expected = run_sequence(Tracker(model, settings=flat), frames, reference_init_box)
    assert np.abs(expected - run_sequence(Tracker(model), frames, reference_init_box)).max() > 1.0
    np.testing.assert_allclose(run_sequence(Tracker(backend=graph, settings=flat), frames, reference_init_box),
                               expected, rtol=0, atol=1e-2)
    assert torch.equal(hann_window(16), Tracker(model).window)


def test_a_track_continues_across_the_switch_to_the_exported_path(exported, reference_frames, reference_init_box):
    """Tracking starts on torch, the exported path is adopted between frames, the boxes go on as one run."""
    variant, model, out = exported
    frames = reference_frames if variant == "t" else reference_frames[:6]
    expected = run_sequence(Tracker(model), frames, reference_init_box)
    tracker = Tracker(model)
    tracker.prepared = PreparedBackend(InferencePath("openvino", "fp32", "exported"),
                                       lambda cancel: create_backend("openvino", model, cache_dir=out, cancel=cancel))
    tracker.initialize(frames[0], reference_init_box)
    boxes, switch_at = [list(reference_init_box)], len(frames) // 2
    for index, frame in enumerate(frames[1:], start=1):
        if index == switch_at:
            tracker.prepared.result(timeout=120)
            assert tracker.switch_to_prepared_backend() == tracker.path
            assert (tracker.backend.name, str(tracker.path)) == ("openvino", "openvino fp32")
        boxes.append(list(tracker.track(frame).box))
    assert tracker.prepared is None and tracker.switch_to_prepared_backend() is None
    np.testing.assert_allclose(np.array(boxes), expected, rtol=0, atol=1e-3)


def test_a_failed_background_export_is_raised_once_and_tracking_goes_on(reference_frames, reference_init_box):
    model = reference_model("t")
    tracker = Tracker(model)

    def failing(_cancel):
        raise RuntimeError("exporting openvino failed (exit code 1)")
    tracker.prepared = PreparedBackend(InferencePath("openvino", "fp32", "exported"), failing)
    tracker.initialize(reference_frames[0], reference_init_box)
    with pytest.raises(RuntimeError):
        tracker.prepared.result(timeout=10)
    with pytest.raises(RuntimeError, match="exit code 1"):
        tracker.switch_to_prepared_backend()
    assert tracker.backend.name == "torch" and tracker.switch_to_prepared_backend() is None
    assert tracker.track(reference_frames[1]).state.name == "TRACKING"
