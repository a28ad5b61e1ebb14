"""Export of a DPTracker to two ONNX graphs, and their conversion to OpenVINO.

A track runs two graphs: ``template`` (once per track: template crop -> its
three token streams) and ``search`` (every frame: template streams + search crop
-> score map and the box at the peak of the Hann-windowed score map, with the
size and offset branches run only around that peak). The model's behaviour
survives export exactly:

* T's gated blocks become ONNX ``If`` nodes (``torch.cond``), so the graph runs
  a block only when its gate fires, as the eager model does, frame by frame;
* B's candidate elimination is static-shaped (sort, gather, scatter) and its
  CTR_POINT template mask is the same for every box, so it is a graph constant.

Tracing a graph is the slow part of an export (about 50 s for T's two graphs on one core), and the
traced graph depends on the architecture, not on the weights: ``export_graph`` keeps each traced
graph, unoptimised so that every weight is still an initializer named after its state-dict key, in
the cache under a key of the architecture and the code that traced it, and exports other weights of
the same architecture by writing their values into it (seconds).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import pathlib
import shutil
import tempfile
import warnings

import torch
from torch import nn

from ..environment import cache_root
from ..model import DPTracker, TokenStreams
from ..model.gates import GateExecution
from ..model.head import hann_window

STREAM_NAMES = ("template_tokens", "template_illu", "template_view")
OUTPUT_NAMES = ("score_map", "box")


def stream_names(model: DPTracker) -> list[str]:
    """The template streams this configuration has (prompt streams exist only with PFI)."""
    return list(STREAM_NAMES if model.config.pfi else STREAM_NAMES[:1])


class TemplateGraph(nn.Module):
    def __init__(self, model: DPTracker):
        super().__init__()
        self.model = model

    def forward(self, template: torch.Tensor):
        streams = self.model.encode_template(template)
        return tuple(s for s in (streams.tokens, streams.illu, streams.view) if s is not None)


class SearchGraph(nn.Module):
    """Template streams + search crop -> score map and the box at the Hann-windowed peak."""

    def __init__(self, model: DPTracker):
        super().__init__()
        self.model = model
        self.register_buffer("window", hann_window(model.config.search_grid))

    def forward(self, *inputs: torch.Tensor):
        *streams, search = inputs
        template = TokenStreams(*streams, *(None,) * (3 - len(streams)))
        return tuple(self.model.track_peak(template, search, self.window,
                                           self.model.ce_template_mask(search.shape[0], search.device),
                                           gates=GateExecution.GRAPH))


@dataclasses.dataclass(frozen=True)
class ExportedModel:
    """Where the two graphs of one export are, and what they expect."""

    directory: pathlib.Path
    suffix: str                    # ".onnx" or ".xml"
    streams: tuple[str, ...]

    @property
    def template_path(self) -> pathlib.Path:
        return self.directory / f"template{self.suffix}"

    @property
    def search_path(self) -> pathlib.Path:
        return self.directory / f"search{self.suffix}"

    def write_manifest(self, **extra) -> None:
        write_manifest(self.directory, suffix=self.suffix, streams=list(self.streams), **extra)

    @classmethod
    def read(cls, directory: str | os.PathLike) -> ExportedModel:
        data = read_manifest(directory)
        return cls(pathlib.Path(directory), data["suffix"], tuple(data["streams"]))


MANIFEST = "dptracker_export.json"


def write_manifest(directory: pathlib.Path, **fields) -> None:
    (directory / MANIFEST).write_text(json.dumps(fields, indent=1))


def read_manifest(directory: str | os.PathLike) -> dict:
    """An export folder's manifest; FileNotFoundError where there is no (finished) export."""
    manifest = pathlib.Path(directory) / MANIFEST
    if not manifest.is_file():
        raise FileNotFoundError(f"{directory} holds no DPTracker export (no {MANIFEST})")
    return json.loads(manifest.read_text())


def quiet_exporter():
    for name in ("torch.onnx", "torch.export", "torch._dynamo"):
        logging.getLogger(name).setLevel(logging.ERROR)
    # torch 2.13's own exporter copies pytree specs through a class it has deprecated; nothing of
    # ours uses it, and the warning would reach every user of a first start.
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                            category=FutureWarning)


def export_code_signature() -> bytes:
    """The source of everything an export depends on, and the versions of torch, the runtimes and NNCF."""
    from importlib import metadata

    package = pathlib.Path(__file__).resolve().parent.parent
    # The int8 export also depends on its calibration crops: the scene generator and the crop code.
    sources = sorted([*(package / "model").glob("*.py"), *(package / "export").glob("*.py"),
                      *(package / "synthetic").glob("*.py"), package / "crop.py"])
    versions = []
    for name in ("torch", "onnx", "onnxscript", "onnxruntime", "openvino", "nncf"):
        try:
            versions.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name}=none")
    return b"".join(p.read_bytes() for p in sources) + ";".join(versions).encode()


def _architecture_key(module: nn.Module, inputs: tuple[torch.Tensor, ...], input_names, output_names) -> str:
    """What the traced graph of ``module`` depends on: its class, the shapes of its state and of its
    inputs, the names, and the export code with its libraries; not the values of the weights."""
    digest = hashlib.sha256(type(module).__qualname__.encode())
    for key, tensor in module.state_dict().items():
        digest.update(f"{key}:{tuple(tensor.shape)}:{tensor.dtype};".encode())
    digest.update(repr([(tuple(x.shape), x.dtype) for x in inputs]).encode())
    digest.update(repr((list(input_names), list(output_names))).encode())
    digest.update(export_code_signature())
    return digest.hexdigest()[:20]


def _all_initializers(graph):
    """The graph's initializers, those of its subgraphs (T's gated ``If`` branches) included."""
    import onnx

    yield from graph.initializer
    for node in graph.node:
        for attribute in node.attribute:
            if attribute.type == onnx.AttributeProto.GRAPH:
                yield from _all_initializers(attribute.g)


def _write_weights(traced: pathlib.Path, module: nn.Module, path: pathlib.Path) -> None:
    """``traced`` with the values of ``module``'s state written into its initializers, optimised
    (constant folding: transposed weights become constants), saved as ``path``."""
    import onnx
    import onnx_ir
    from onnx import numpy_helper
    from onnxscript import optimizer

    graph = onnx.load(traced)
    state = {key: tensor.detach().cpu().contiguous().numpy() for key, tensor in module.state_dict().items()}
    for initializer in _all_initializers(graph.graph):
        if initializer.name not in state:
            continue
        value = state[initializer.name]
        if tuple(initializer.dims) != value.shape or numpy_helper.to_array(initializer).dtype != value.dtype:
            raise ValueError(f"the cached graph {traced} does not fit {initializer.name} {value.shape} {value.dtype}")
        initializer.CopyFrom(numpy_helper.from_array(value, initializer.name))
    model = onnx_ir.from_proto(graph)
    optimizer.optimize_ir(model)
    onnx_ir.save(model, path, external_data=f"{path.name}.data")


def export_graph(module: nn.Module, inputs: tuple[torch.Tensor, ...], path: pathlib.Path,
                 input_names, output_names) -> None:
    """Write ``module`` applied to ``inputs`` as the ONNX graph ``path``, tracing only an architecture
    the cache does not hold yet."""
    module = module.eval()
    traced_dir = cache_root() / "traced" / _architecture_key(module, inputs, input_names, output_names)
    traced = traced_dir / "graph.onnx"
    if not traced.is_file():
        quiet_exporter()
        traced_dir.parent.mkdir(parents=True, exist_ok=True)
        partial = pathlib.Path(tempfile.mkdtemp(prefix=f".{traced_dir.name}-", dir=traced_dir.parent))
        try:
            with torch.no_grad():
                torch.onnx.export(module, inputs, partial / traced.name, dynamo=True, optimize=False,
                                  input_names=list(input_names), output_names=list(output_names), verbose=False)
            try:
                os.rename(partial, traced_dir)
            except OSError:   # another process traced it first
                pass
        finally:
            shutil.rmtree(partial, ignore_errors=True)
    _write_weights(traced, module, path)


def export_template_graph(model: DPTracker, path: pathlib.Path) -> tuple[torch.Tensor, ...]:
    """Write the template graph (crop -> token streams) as ONNX; returns its streams for a zero crop,
    example inputs for the search graphs."""
    size = model.config.template_size
    template = torch.zeros(1, 3, size, size)
    with torch.no_grad():
        streams = TemplateGraph(model)(template)
    export_graph(TemplateGraph(model), (template,), path, ["template"], stream_names(model))
    return streams


def export_onnx(model: DPTracker, directory: str | os.PathLike) -> ExportedModel:
    """Write ``template.onnx`` and ``search.onnx`` (dynamo exporter) for ``model``."""
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    config = model.config
    model = model.eval()
    search = torch.zeros(1, 3, config.search_size, config.search_size)
    names = stream_names(model)
    exported = ExportedModel(directory, ".onnx", tuple(names))
    streams = export_template_graph(model, exported.template_path)
    export_graph(SearchGraph(model), (*streams, search), exported.search_path, [*names, "search"], OUTPUT_NAMES)
    exported.write_manifest(variant=config.name, pfi=config.pfi, pip=config.pip, dvp=config.dvp)
    return exported


def export_openvino(onnx_export: ExportedModel, directory: str | os.PathLike) -> ExportedModel:
    """Convert both ONNX graphs to OpenVINO IR (float32 weights; precision is chosen at compile time)."""
    import openvino as ov

    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    exported = ExportedModel(directory, ".xml", onnx_export.streams)
    for source, target in ((onnx_export.template_path, exported.template_path),
                           (onnx_export.search_path, exported.search_path)):
        ov.save_model(ov.convert_model(source), target, compress_to_fp16=False)
    exported.write_manifest()
    return exported
