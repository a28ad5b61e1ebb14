"""Traced graphs, kept per architecture: an export traces a network only once.

Tracing (``torch.onnx.export``, dynamo) is most of an export: about 50 s of the 72 s for T's two
graphs on one AVX2 core. The traced graph depends on the architecture, not on the weights, so it is
kept as a *skeleton*: the unoptimised graph (every weight still an initializer named after its
state-dict key) with the weights' data and the exporter's per-node stack traces removed, a few hundred
kilobytes. ``export_graph`` writes a module's weights into the skeleton of its architecture and
optimises the result (constant folding), in seconds; it traces only an architecture it has no
skeleton for. Skeletons are looked up in the cache (``<cache>/traced/<key>.onnx``), then among those
shipped with the package (``dptracker_core/assets/traced/``: T's and B's default graphs, made by
``tools/ship_traced_graphs.py``).

The key hashes what a trace depends on: the wrapper's class, the names, shapes and dtypes of its
state and of its inputs, the input and output names, the model and export code, and the versions of
torch and the ONNX libraries.
"""
from __future__ import annotations

import hashlib
import logging
import os
import pathlib
import tempfile
import warnings

import torch
from torch import nn

from ..environment import cache_root

SHIPPED = pathlib.Path(__file__).resolve().parent.parent / "assets" / "traced"


def quiet_exporter() -> None:
    for name in ("torch.onnx", "torch.export", "torch._dynamo"):
        logging.getLogger(name).setLevel(logging.ERROR)
    # torch 2.13's own exporter copies pytree specs through a class it has deprecated; nothing of
    # ours uses it, and the warning would reach every user of a first start.
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                            category=FutureWarning)


def _versions(names) -> str:
    from importlib import metadata

    versions = []
    for name in names:
        try:
            versions.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name}=none")
    return ";".join(versions)


def trace_code_signature() -> bytes:
    """The source a trace depends on (the model and the export wrappers), and the tracing libraries' versions."""
    package = pathlib.Path(__file__).resolve().parent.parent
    sources = sorted([*(package / "model").glob("*.py"), *(package / "export").glob("*.py")])
    return b"".join(p.read_bytes() for p in sources) + _versions(("torch", "onnx", "onnxscript", "onnx-ir")).encode()


def export_code_signature() -> bytes:
    """The source of everything an export depends on, and the versions of torch, the runtimes and NNCF."""
    package = pathlib.Path(__file__).resolve().parent.parent
    # The int8 export also depends on its calibration crops: the scene generator and the crop code.
    sources = sorted([*(package / "synthetic").glob("*.py"), package / "crop.py"])
    return (trace_code_signature() + b"".join(p.read_bytes() for p in sources)
            + _versions(("onnxruntime", "openvino", "nncf")).encode())


def architecture_key(module: nn.Module, inputs: tuple[torch.Tensor, ...], input_names, output_names) -> str:
    """What the traced graph of ``module`` depends on; not the values of its weights."""
    digest = hashlib.sha256(type(module).__qualname__.encode())
    for key, tensor in module.state_dict().items():
        digest.update(f"{key}:{tuple(tensor.shape)}:{tensor.dtype};".encode())
    digest.update(repr([(tuple(x.shape), x.dtype) for x in inputs]).encode())
    digest.update(repr((list(input_names), list(output_names))).encode())
    digest.update(trace_code_signature())
    return digest.hexdigest()[:20]


def _graphs(graph):
    """The graph and its subgraphs (T's gated ``If`` branches)."""
    import onnx

    yield graph
    for node in graph.node:
        for attribute in node.attribute:
            if attribute.type == onnx.AttributeProto.GRAPH:
                yield from _graphs(attribute.g)


def _skeleton(traced: pathlib.Path, state_names: set[str]):
    """The traced graph without the state's data (dims and dtypes stay) and without per-node metadata."""
    import onnx

    model = onnx.load(traced, load_external_data=False)
    for graph in _graphs(model.graph):
        for node in graph.node:
            del node.metadata_props[:]
            node.doc_string = ""
        for initializer in graph.initializer:
            if initializer.name in state_names:
                del initializer.external_data[:]
                initializer.data_location = onnx.TensorProto.DEFAULT
                initializer.ClearField("raw_data")
    return model


def _trace(module: nn.Module, inputs, input_names, output_names, target: pathlib.Path) -> None:
    import onnx

    quiet_exporter()
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{target.stem}-", dir=target.parent) as partial:
        traced = pathlib.Path(partial) / "graph.onnx"
        with torch.no_grad():
            torch.onnx.export(module, inputs, traced, dynamo=True, optimize=False,
                              input_names=list(input_names), output_names=list(output_names), verbose=False)
        onnx.save(_skeleton(traced, set(module.state_dict())), pathlib.Path(partial) / target.name)
        os.replace(pathlib.Path(partial) / target.name, target)   # whole, also when another process traced it too


def _write_weights(skeleton: pathlib.Path, module: nn.Module, path: pathlib.Path) -> None:
    """``skeleton`` with ``module``'s state written into its initializers, optimised, saved as ``path``."""
    import onnx
    import onnx_ir
    from onnx import helper, numpy_helper
    from onnxscript import optimizer

    model = onnx.load(skeleton)
    state = {key: tensor.detach().cpu().contiguous().numpy() for key, tensor in module.state_dict().items()}
    for graph in _graphs(model.graph):
        for initializer in graph.initializer:
            if initializer.name not in state:
                continue
            value = state[initializer.name]
            if tuple(initializer.dims) != value.shape or helper.tensor_dtype_to_np_dtype(initializer.data_type) != value.dtype:
                raise ValueError(f"the traced graph {skeleton} does not fit {initializer.name} {value.shape} {value.dtype}")
            initializer.CopyFrom(numpy_helper.from_array(value, initializer.name))
    ir_model = onnx_ir.from_proto(model)
    optimizer.optimize_ir(ir_model)
    onnx_ir.save(ir_model, path, external_data=f"{path.name}.data")


def export_graph(module: nn.Module, inputs: tuple[torch.Tensor, ...], path: pathlib.Path,
                 input_names, output_names) -> None:
    """Write ``module`` applied to ``inputs`` as the ONNX graph ``path``, tracing only an architecture
    without a skeleton in the cache or among the shipped ones."""
    module = module.eval()
    name = f"{architecture_key(module, inputs, input_names, output_names)}.onnx"
    skeleton = next((p for p in (cache_root() / "traced" / name, SHIPPED / name) if p.is_file()), None)
    if skeleton is None:
        skeleton = cache_root() / "traced" / name
        _trace(module, inputs, input_names, output_names, skeleton)
    _write_weights(skeleton, module, path)
