"""Export of a DPTracker to two ONNX graphs, and their conversion to OpenVINO.

A track runs two graphs: ``template`` (once per track: template crop -> its
three token streams) and ``search`` (every frame: template streams + search crop
-> score map and the box at the peak of the windowed score map, with the
size and offset branches run only around that peak; the window is an input, so
that the tracker's window setting needs no new export). The model's behaviour
survives export exactly:

* T's gated blocks become ONNX ``If`` nodes (``torch.cond``), so the graph runs
  a block only when its gate fires, as the eager model does, frame by frame;
* B's candidate elimination is static-shaped (sort, gather, scatter) and its
  CTR_POINT template mask is the same for every box, so it is a graph constant.

Each graph goes through ``export.traced.export_graph``: a network is traced once per architecture.
"""
from __future__ import annotations

import dataclasses
import json
import os
import pathlib

import torch
from torch import nn

from ..model import DPTracker, TokenStreams
from ..model.gates import GateExecution
from .traced import export_graph

STREAM_NAMES = ("template_tokens", "template_illu", "template_view")
OUTPUT_NAMES = ("score_map", "box")
WINDOW = "window"   # the search graph's last input: the score map's window, (1, 1, grid, grid)


def example_window(model: DPTracker) -> torch.Tensor:
    """The window an export is traced with (its values do not enter the graph)."""
    return torch.ones(1, 1, model.config.search_grid, model.config.search_grid)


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
    """Template streams + search crop + window -> score map and the box at the windowed peak."""

    def __init__(self, model: DPTracker):
        super().__init__()
        self.model = model

    def forward(self, *inputs: torch.Tensor):
        *streams, search, window = inputs
        template = TokenStreams(*streams, *(None,) * (3 - len(streams)))
        return tuple(self.model.track_peak(template, search, window,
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
    export_graph(SearchGraph(model), (*streams, search, example_window(model)), exported.search_path,
                 [*names, "search", WINDOW], OUTPUT_NAMES)
    exported.write_manifest(variant=config.name, pfi=config.pfi, pip=config.pip, dvp=config.dvp)
    return exported


# OpenVINO's names (INFERENCE_PRECISION_HINT) of the precisions its backends run.
OPENVINO_PRECISIONS = {"fp32": "f32", "bf16": "bf16", "fp16": "f16"}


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
