"""The export cache: exports run in a child process and land whole, or not at all."""
import json
import os

import pytest

from dptracker_core.export import ExportedModel
from dptracker_core.tracker.registry import _export_once


def write_fake_export(source, directory, suffix):
    (directory / "pid").write_text(str(os.getpid()))
    (directory / "dptracker_export.json").write_text(json.dumps({"suffix": suffix, "streams": ["template_tokens"]}))


def failing_export(source, directory):
    raise RuntimeError("the exporter broke")


def test_export_runs_in_a_child_and_is_then_reused(tmp_path):
    target = tmp_path / "cache" / "onnx"
    exported = _export_once(target, ExportedModel, write_fake_export, None, ".onnx")
    assert exported.suffix == ".onnx" and exported.directory == target
    child_pid = int((target / "pid").read_text())
    assert child_pid != os.getpid()
    # A second call reads the export; it does not export again.
    _export_once(target, ExportedModel, failing_export, None)
    assert int((target / "pid").read_text()) == child_pid


def test_a_failed_export_raises_and_leaves_nothing(tmp_path):
    target = tmp_path / "cache" / "onnx"
    with pytest.raises(RuntimeError, match="exporting onnx failed"):
        _export_once(target, ExportedModel, failing_export, None)
    assert list((tmp_path / "cache").iterdir()) == []


@pytest.mark.slow
def test_other_weights_of_a_traced_architecture_are_exported_without_tracing(tmp_path, monkeypatch):
    """An architecture without a skeleton is traced once; other weights of it go into that skeleton, and
    their graph gives their own outputs."""
    import numpy as np
    import onnxruntime
    import torch

    from dptracker_core.export.graphs import TemplateGraph, stream_names
    from dptracker_core.export.traced import export_graph
    from dptracker_core.model import build_model

    monkeypatch.setenv("DPTRACKER_CACHE", str(tmp_path / "cache"))
    traces = []
    trace = torch.onnx.export
    monkeypatch.setattr(torch.onnx, "export", lambda *args, **kwargs: traces.append(1) or trace(*args, **kwargs))
    torch.manual_seed(0)   # prompt-free T: an architecture the package ships no skeleton for
    first = build_model("t", mine=False, pfi=False, pip=False, dvp=False)
    torch.manual_seed(1)
    second = build_model("t", mine=False, pfi=False, pip=False, dvp=False)
    template = torch.rand(1, 3, first.config.template_size, first.config.template_size)
    for model, name in ((first, "first.onnx"), (second, "second.onnx")):
        export_graph(TemplateGraph(model), (template,), tmp_path / name, ["template"], stream_names(model))
    assert len(traces) == 1
    with torch.no_grad():
        expected = TemplateGraph(second)(template)
        first_outputs = TemplateGraph(first)(template)
    session = onnxruntime.InferenceSession(str(tmp_path / "second.onnx"), providers=["CPUExecutionProvider"])
    outputs = session.run(None, {"template": template.numpy()})
    for output, want, other in zip(outputs, expected, first_outputs, strict=True):
        np.testing.assert_allclose(output, want.numpy(), rtol=0, atol=1e-4)
        assert np.abs(want.numpy() - other.numpy()).max() > 1e-2   # the weights made a difference
    # The skeleton holds the graph, not the weights: a few hundred kilobytes at most.
    assert all(p.stat().st_size < 1_000_000 for p in (tmp_path / "cache" / "traced").glob("*.onnx"))
