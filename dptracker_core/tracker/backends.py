"""Inference backends behind one small interface, selected by name.

A backend turns the normalised template crop into whatever it keeps for the
track (``encode_template``) and, per frame, the normalised search crop into the
score map and the box at the peak of the score map times the tracker's window
(``predict``). Mapping that box back to the image stays in the tracker, so every
backend shares it exactly.
"""
from __future__ import annotations

import copy
from typing import Protocol

import numpy as np
import torch

from ..environment import import_onnxruntime
from ..export.graphs import OPENVINO_PRECISIONS
from ..model import DPTracker
from ..model.head import HeadPeak

PRECISIONS = {"fp32": None, "fp16": torch.float16, "bf16": torch.bfloat16}


class InferenceBackend(Protocol):
    name: str
    precision: str

    def ce_template_mask(self) -> torch.Tensor | None: ...

    def encode_template(self, template: torch.Tensor) -> object: ...

    def predict(self, template: object, search: torch.Tensor, ce_template_mask: torch.Tensor | None,
                window: torch.Tensor) -> HeadPeak: ...


class TorchBackend:
    """Eager torch on CPU or CUDA, in fp32 or in fp16/bf16.

    Reduced precision runs a copy of the network cast to that dtype rather than
    under autocast: autocast casts every weight again on each call, which on a CPU
    costs about as much as the bf16 matrix products save.
    """

    name = "torch"

    def __init__(self, model: DPTracker, device: str = "cpu", precision: str = "fp32"):
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; expected one of {sorted(PRECISIONS)}")
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise RuntimeError(f"device {device!r} requested but torch sees no CUDA device")
        self.dtype = PRECISIONS[precision] or torch.float32
        if self.dtype != torch.float32:
            model = copy.deepcopy(model).to(self.dtype)
        self.model = model.eval().to(device)
        self.device = torch.device(device)
        self.precision = precision

    def ce_template_mask(self):
        return self.model.ce_template_mask()

    def encode_template(self, template: torch.Tensor):
        with torch.inference_mode():
            return self.model.encode_template(template.to(self.device, self.dtype))

    def predict(self, template, search, ce_template_mask, window):
        with torch.inference_mode():
            mask = ce_template_mask.to(self.device) if ce_template_mask is not None else None
            out = self.model.track_peak(template, search.to(self.device, self.dtype),
                                        window.to(self.device, self.dtype), mask)
        return HeadPeak(*(t.float().cpu() for t in out))


class GraphBackend:
    """Shared logic of the exported two-graph backends (see ``dptracker_core.export``)."""

    name = "graph"

    def __init__(self, exported):
        self.exported = exported

    def _run_template(self, template: np.ndarray) -> list[np.ndarray]:
        raise NotImplementedError

    def _run_search(self, inputs: list[np.ndarray]) -> list[np.ndarray]:
        raise NotImplementedError

    def ce_template_mask(self):
        return None  # a constant inside the search graph

    def encode_template(self, template: torch.Tensor):
        return self._run_template(template.numpy())

    def predict(self, template, search, ce_template_mask, window):
        outputs = self._run_search([*template, search.numpy(), window.numpy()])
        return HeadPeak(*(torch.from_numpy(np.asarray(o, dtype=np.float32)) for o in outputs))


class OnnxRuntimeBackend(GraphBackend):
    name = "onnxruntime"
    precision = "fp32"

    def __init__(self, exported, device: str = "cpu", num_threads: int | None = 1):
        ort = import_onnxruntime()
        super().__init__(exported)
        options = ort.SessionOptions()
        if num_threads:
            options.intra_op_num_threads = num_threads
            options.inter_op_num_threads = 1
        providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if device.startswith("cuda") \
            else ["CPUExecutionProvider"]
        self.template = ort.InferenceSession(str(exported.template_path), options, providers=providers)
        self.search = ort.InferenceSession(str(exported.search_path), options, providers=providers)
        self._search_inputs = [i.name for i in self.search.get_inputs()]

    def _run_template(self, template):
        return self.template.run(None, {"template": template})

    def _run_search(self, inputs):
        return self.search.run(None, dict(zip(self._search_inputs, inputs, strict=True)))


class OpenVinoBackend(GraphBackend):
    name = "openvino"

    def __init__(self, exported, device: str = "cpu", precision: str = "fp32", num_threads: int | None = 1):
        import openvino as ov

        super().__init__(exported)
        self.precision = precision
        if precision not in OPENVINO_PRECISIONS:
            raise ValueError(f"openvino precision must be one of {sorted(OPENVINO_PRECISIONS)}, got {precision!r}")
        config = {"INFERENCE_PRECISION_HINT": OPENVINO_PRECISIONS[precision], "PERFORMANCE_HINT": "LATENCY"}
        if num_threads:
            config["INFERENCE_NUM_THREADS"] = num_threads
        core = ov.Core()
        target = "GPU" if device.startswith("cuda") or device.upper() == "GPU" else "CPU"
        self.template = core.compile_model(str(exported.template_path), target, config)
        self.search = core.compile_model(str(exported.search_path), target, config)
        self._template_request = self.template.create_infer_request()
        self._search_request = self.search.create_infer_request()

    def _run_template(self, template):
        result = self._template_request.infer([template])
        return [np.array(result[out]) for out in self.template.outputs]

    def _run_search(self, inputs):
        result = self._search_request.infer(inputs)
        return [result[out] for out in self.search.outputs]


class OpenVinoSegmentedBackend(GraphBackend):
    """DPTracker-T in OpenVINO as a chain of graphs (``export.segments``), the gates decided between
    them in fp32: the int8 path (the gated blocks quantized), the bf16 path (``precision="bf16"`` on
    fp32 segments: the stem and the blocks in bf16), or the chain in fp32. Template, gates and head
    always run in fp32."""

    name = "openvino"

    def __init__(self, exported, num_threads: int | None = 1, precision: str | None = None):
        import openvino as ov

        from ..export.segments import compile_segments

        super().__init__(exported)
        if precision not in (None, "bf16"):
            raise ValueError(f"a segmented export runs at its own precision or in bf16, not {precision!r}")
        if precision == "bf16" and exported.precision != "fp32":
            raise ValueError(f"bf16 compiles fp32 segments, not {exported.precision} ones")
        self.precision = precision or exported.precision
        config = {"PERFORMANCE_HINT": "LATENCY", **({"INFERENCE_NUM_THREADS": num_threads} if num_threads else {})}
        self._template, self._chain = compile_segments(ov.Core(), exported, config, precision=precision or "fp32")

    def encode_template(self, template: torch.Tensor):
        return self._template({"template": template.numpy()})

    def predict(self, template, search, ce_template_mask, window):
        outputs, _ = self._chain(template, search.numpy(), window.numpy())
        return HeadPeak(*(torch.from_numpy(np.asarray(outputs[name], dtype=np.float32))
                          for name in ("score_map", "box")))
