"""DPTracker-T's search graph cut into segments, for the reduced-precision paths.

T's reduced paths run its search as a chain of plain graphs, the gates decided between them in
fp32, so that a gate never flips on reduced-precision noise (and NNCF, which cannot calibrate the
one-graph export's ``If`` blocks: a branch that calibration never takes has no data, gets plain
graphs). int8 quantizes the gated blocks; bf16 compiles the stem and the blocks in bf16:

* ``stem``: template streams + search crop -> the streams after the blocks that always run;
* ``gates``: the token sequence -> the probability of every gated block (kept in fp32: the
  decisions must be those of the fp32 model);
* ``block_<i>``: one gated block, run by the backend only when its gate fires, as the eager model
  does (``GateExecution.EAGER``);
* ``head``: final norm and the centre head's peak, as ``DPTracker.track_peak``.

Each graph's inputs and outputs are named after the streams (``seq_x``, ``seq_illu``, ``seq_view``;
an output of the next stream value is ``<name>_next``), so the backend feeds them by name.
"""
from __future__ import annotations

import dataclasses
import os
import pathlib

import numpy as np
import torch
from torch import nn

from ..model import DPTracker, TokenStreams
from ..model.config import PATCH_SIZE
from ..model.gates import gate_probability
from ..model.head import hann_window
from .graphs import (
    OPENVINO_PRECISIONS,
    OUTPUT_NAMES,
    WINDOW,
    example_window,
    export_template_graph,
    read_manifest,
    stream_names,
    write_manifest,
)
from .traced import export_graph

# Prefixed: the exporter names internal values after ops ("view"), and a clash breaks the graph.
SEQUENCE_STREAMS = ("seq_x", "seq_illu", "seq_view")
TOKENS = SEQUENCE_STREAMS[0]     # the patch-token stream: what the gates and the head read
NEXT = "_next"


def _sequence_names(model: DPTracker, block=None) -> list[str]:
    """The streams a segment carries: all three with PFI (only ``x`` for a block without PFI)."""
    if not model.config.pfi or (block is not None and not block.has_pfi):
        return [TOKENS]
    return list(SEQUENCE_STREAMS)


class StemSegment(nn.Module):
    def __init__(self, model: DPTracker):
        super().__init__()
        self.model = model

    def forward(self, *inputs: torch.Tensor):
        *streams, search = inputs
        backbone = self.model.backbone
        template = TokenStreams(*streams, *(None,) * (3 - len(streams)))
        x, illu, view = backbone.join(template, backbone.embed(search, backbone.pos_embed_x))
        for block in backbone.blocks[:self.model.config.gated_from_block]:
            x, illu, view, _ = block(x, illu, view)
        return tuple(s for s in (x, illu, view) if s is not None)


class GatesSegment(nn.Module):
    def __init__(self, model: DPTracker):
        super().__init__()
        self.blocks = model.backbone.blocks[model.config.gated_from_block:]

    def forward(self, x: torch.Tensor):
        return torch.cat([gate_probability(block.active_score_module, x) for block in self.blocks], dim=1)


class BlockSegment(nn.Module):
    def __init__(self, model: DPTracker, index: int):
        super().__init__()
        self.block = model.backbone.blocks[index]
        self.pfi = self.block.has_pfi

    def forward(self, *streams: torch.Tensor):
        x, illu, view = (*streams, None, None)[:3]
        out = self.block(x, illu, view)[:3]
        return tuple(out) if self.pfi else out[0]


class HeadSegment(nn.Module):
    def __init__(self, model: DPTracker):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor, window: torch.Tensor):
        search_tokens = self.model.backbone.norm(x)[:, -self.model.config.num_search_tokens:]
        return tuple(self.model.box_head.peak(search_tokens, window))


@dataclasses.dataclass(frozen=True)
class SegmentedExport:
    """Where the graphs of one segmented export are: template, stem, gates, one per gated block, head."""

    directory: pathlib.Path
    suffix: str
    streams: tuple[str, ...]
    blocks: tuple[int, ...]

    @property
    def template_path(self) -> pathlib.Path:
        return self.directory / f"template{self.suffix}"

    def path(self, segment: str) -> pathlib.Path:
        return self.directory / f"{segment}{self.suffix}"

    @property
    def segments(self) -> list[str]:
        return ["stem", "gates", *(f"block_{i}" for i in self.blocks), "head"]

    @property
    def precision(self) -> str:
        return read_manifest(self.directory).get("precision", "fp32")

    def write_manifest(self, **extra) -> None:
        write_manifest(self.directory, suffix=self.suffix, streams=list(self.streams), blocks=list(self.blocks),
                       **extra)

    @classmethod
    def read(cls, directory: str | os.PathLike) -> SegmentedExport:
        data = read_manifest(directory)
        directory = pathlib.Path(directory)
        if "blocks" not in data:
            raise FileNotFoundError(f"{directory} holds a one-graph export, not a segmented one")
        return cls(directory, data["suffix"], tuple(data["streams"]), tuple(data["blocks"]))


def export_segments_onnx(model: DPTracker, directory: str | os.PathLike) -> SegmentedExport:
    """Write the template graph and the search segments of a gated model (T) as ONNX."""
    config = model.config
    if config.gated_from_block is None or config.ce_blocks:
        raise ValueError(f"segmented export is for gated models without candidate elimination, not {config.name}")
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    blocks = tuple(range(config.gated_from_block, config.depth))
    exported = SegmentedExport(directory, ".onnx", tuple(stream_names(model)), blocks)
    search = torch.zeros(1, 3, config.search_size, config.search_size)
    sequence = _sequence_names(model)
    streams = export_template_graph(model, exported.template_path)
    with torch.no_grad():
        tokens = StemSegment(model)(*streams, search)
    export_graph(StemSegment(model), (*streams, search), exported.path("stem"), [*exported.streams, "search"],
                 [n + NEXT for n in sequence])
    export_graph(GatesSegment(model), (tokens[0],), exported.path("gates"), [TOKENS], ["probabilities"])
    for index in blocks:
        names = _sequence_names(model, model.backbone.blocks[index])
        export_graph(BlockSegment(model, index), tuple(tokens[:len(names)]), exported.path(f"block_{index}"),
                     names, [n + NEXT for n in names])
    export_graph(HeadSegment(model), (tokens[0], example_window(model)), exported.path("head"), [TOKENS, WINDOW],
                 OUTPUT_NAMES)
    exported.write_manifest(variant=config.name)
    return exported


class SegmentChain:
    """Runs a segmented export's search segments in order, skipping blocks whose gate stays shut.

    ``compiled`` maps a segment name to a callable taking and returning ``{name: array}``.
    ``record``, if given, receives every segment's inputs (gated blocks' inputs too when they
    are skipped: calibration needs data for every block).
    """

    def __init__(self, blocks: tuple[int, ...], compiled: dict):
        self.blocks = blocks
        self.compiled = compiled

    def __call__(self, template_streams: dict, search: np.ndarray, window: np.ndarray,
                 record=None) -> tuple[dict, list[int]]:
        """The head's outputs (its peak read through ``window``) and the gated blocks that ran."""
        state = self._step("stem", {**template_streams, "search": search}, record)
        ran, probabilities = [], None
        for position, index in enumerate(self.blocks):
            name = f"block_{index}"
            if probabilities is None:   # the tokens changed: the gates see a new sequence
                probabilities = self.compiled["gates"]({TOKENS: state[TOKENS]})["probabilities"][0]
            if probabilities[position] > 0.5:
                ran.append(index)
                state.update(self._step(name, state, record))
                probabilities = None
            elif record is not None:
                record(name, {k: state[k] for k in self.compiled[name].input_names})
        return self._step("head", {**state, WINDOW: window}, record), ran

    def _step(self, name: str, feeds: dict, record) -> dict:
        segment = self.compiled[name]
        inputs = {k: feeds[k] for k in segment.input_names}
        if record is not None:
            record(name, inputs)
        return {k.removesuffix(NEXT): v for k, v in segment(inputs).items()}


class OpenVinoSegment:
    """One compiled segment with its own infer request, called with and returning ``{name: array}``."""

    def __init__(self, compiled):
        self.request = compiled.create_infer_request()
        self.input_names = [port.get_any_name() for port in compiled.inputs]
        self.outputs = compiled.outputs

    def __call__(self, inputs: dict) -> dict:
        result = self.request.infer(inputs)
        return {port.get_any_name(): result[port] for port in self.outputs}


# Segments that a bf16 chain computes in bf16: those holding transformer blocks. The template
# (once per track), the gates (the decisions) and the head (box precision) stay fp32.
BF16_SEGMENTS = ("stem", "block_")


def segment_precision(name: str, precision: str) -> str:
    """The precision segment ``name`` of a ``precision`` chain is compiled at ("fp32" or "bf16")."""
    return precision if precision == "bf16" and name.startswith(BF16_SEGMENTS) else "fp32"


def compile_segments(core, exported: SegmentedExport, config: dict, models: dict | None = None,
                     precision: str = "fp32") -> tuple:
    """(template, chain) of an OpenVINO segmented export, compiled for the CPU with ``config`` and
    each segment's ``segment_precision``; ``models`` (name -> ``ov.Model``) stands in for the files
    where given."""
    models = models or {}

    def compiled(name):
        hint = OPENVINO_PRECISIONS[segment_precision(name, precision)]
        return OpenVinoSegment(core.compile_model(models.get(name, str(exported.path(name))), "CPU",
                                                  {**config, "INFERENCE_PRECISION_HINT": hint}))

    return compiled("template"), SegmentChain(exported.blocks, {name: compiled(name) for name in exported.segments})


# Segments that int8 quantizes: the gated blocks. The gates stay fp32 (the decisions), the head too
# (box precision), and the stem too: its prompters' convolutions ran slower in int8 than in fp32 on a
# Xeon without VNNI (24.3 vs 22.6 ms), while a block ran 13 % faster (7.5 vs 8.7 ms).
QUANTIZED_SEGMENTS = ("block_",)


def export_segments_openvino(onnx_export: SegmentedExport, directory: str | os.PathLike,
                             calibration: list[tuple[np.ndarray, np.ndarray]] | None = None) -> SegmentedExport:
    """Convert the segments to OpenVINO IR: fp32, or with ``calibration`` the stem and the blocks
    quantized to int8 by NNCF (static, symmetric, transformer preset), calibrated on the inputs each
    segment sees when the fp32 segments run on ``calibration``'s (template crop, search crop) pairs
    (network-normalised)."""
    import openvino as ov

    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    exported = SegmentedExport(directory, ".xml", onnx_export.streams, onnx_export.blocks)
    models = {name: ov.convert_model(onnx_export.path(name)) for name in ["template", *exported.segments]}
    if calibration is not None:
        models = _quantized(exported, models, calibration)
    for name, model in models.items():
        ov.save_model(model, exported.path(name), compress_to_fp16=False)
    exported.write_manifest(precision="int8" if calibration is not None else "fp32",
                            calibration_pairs=len(calibration or ()))
    return exported


def _quantized(exported: SegmentedExport, models: dict, calibration) -> dict:
    import nncf
    import openvino as ov

    template, chain = compile_segments(ov.Core(), exported, {}, models)
    recorded: dict[str, list[dict]] = {name: [] for name in exported.segments}
    for template_crop, search_crop in calibration:
        window = hann_window(search_crop.shape[-1] // PATCH_SIZE).numpy()   # the official window
        chain(template({"template": template_crop}), search_crop, window,
              record=lambda name, inputs: recorded[name].append(dict(inputs)))
    nncf.set_log_level(40)
    return {name: nncf.quantize(model, nncf.Dataset(recorded[name]), subset_size=len(recorded[name]),
                                model_type=nncf.ModelType.TRANSFORMER)
            if name.startswith(QUANTIZED_SEGMENTS) else model
            for name, model in models.items()}
