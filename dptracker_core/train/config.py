"""Training configuration: a YAML file plus ``key.sub=value`` overrides from the command line.

Every section is a plain dataclass; unknown keys are an error naming the key, so a typo in a
config or an override never silently does nothing. Dataset roots live in the YAML
(``data.datasets[i].options.root``) or come from ``--root NAME=PATH``; none is in code.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .losses import LossWeights


class ConfigError(ValueError):
    """A config file or override that does not fit the schema."""


@dataclass
class DatasetEntry:
    name: str                       # a reader of dptracker_core.data.registry.READERS
    weight: float = 1.0             # sampling ratio (DATASETS_RATIO)
    options: dict = field(default_factory=dict)   # reader keyword arguments, e.g. root
    prerender: str | None = None    # this dataset's own data.prerender (None: data.prerender)


@dataclass
class DataConfig:
    datasets: list = field(default_factory=list)  # of DatasetEntry
    samples_per_epoch: int = 60000
    max_gap: int = 200
    min_sequence_length: int = 20
    min_visible_frames: int = 5
    num_workers: int = 0
    # Render/read every frame of every sequence once and keep it in memory as JPEG bytes
    # ("jpeg", quality 92 as the UAVDark135 writer) or raw arrays ("raw"); "none" reads on demand.
    prerender: str = "none"
    prerender_workers: int = 0      # processes that prerender (forked; 0 or 1: this one)
    # The search crop's box jitter (OSTrack: centre 3, scale 0.25, log-normal). A larger scale jitter
    # puts the target at more sizes in the crop, so the size head has to measure it rather than
    # repeat the crop's prior (docs/model-card.md, the size study).
    search_center_jitter: float = 3.0
    search_scale_jitter: float = 0.25


@dataclass
class TrainConfig:
    epochs: int = 30
    batch_size: int = 32            # global batch: split over the ranks (rank r takes r::world)
    lr: float = 4e-4
    weight_decay: float = 1e-4
    backbone_multiplier: float = 0.1   # full mode: backbone lr = lr * multiplier (official)
    schedule: str = "step"          # "step": x lr_drop_factor from epoch lr_drop_epoch; "cosine"
    lr_drop_epoch: int = 24
    lr_drop_factor: float = 0.1
    min_lr_factor: float = 0.0      # cosine floor, relative to lr
    warmup_iters: int = 0           # linear warm-up from 0 over this many iterations
    grad_clip: float = 0.1          # max global grad norm, 0 disables
    amp: bool = False               # CUDA: fp16 autocast + GradScaler (official AMP switch)
    amp_dtype: str = "float16"      # CUDA autocast dtype with amp: "float16" (scaled) or "bfloat16" (no scaler)
    cpu_bf16: bool = False          # CPU: bfloat16 autocast for the network forward
    sync_bn: bool = True            # DDP: batch statistics over the global batch (see trainer docs)
    # Prompt mode: keep frozen modules (the head's BatchNorm) in eval mode, with their pretrained
    # statistics. Off: as the official trainer, their running statistics follow the batches.
    frozen_modules_eval: bool = False
    num_threads: int = 0            # torch.set_num_threads when > 0
    max_minutes: float = 0.0        # time box: checkpoint and stop after this many minutes (0: none)
    checkpoint_every_minutes: float = 0.0   # extra mid-epoch checkpoints (last.pth.tar)
    keep_epoch_checkpoints: bool = True     # also keep <net>_ep%04d.pth.tar for every epoch
    log_every: int = 1              # CSV row every this many iterations
    progress: bool = True           # tqdm bar on rank 0


@dataclass
class ModelConfig:
    variant: str = "t"
    flags: dict = field(default_factory=dict)     # build_model flags: pfi, pip, dvp, mine
    pretrained: str | None = None   # weights to start from (required in practice for prompt mode)
    # From-scratch initialisation (no pretrained weights): "default" keeps PyTorch's layer init;
    # "vit" applies timm's ViT init (trunc-normal 0.02 Linear weights, zero biases, unit LayerNorm).
    init: str = "default"
    score_bias: float | None = None  # set the centre-score logit bias (CenterNet prior -2.19 ~ p=0.1)


@dataclass
class Config:
    mode: str = "prompt"            # "prompt": only prompt modules train; "full": everything
    seed: int = 42
    output_dir: str = "output/train"
    device: str = "auto"            # auto | cpu | cuda
    resume: str | None = None       # a checkpoint path, or "auto": <output_dir>/checkpoints/last.pth.tar if any
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    loss: LossWeights = field(default_factory=LossWeights)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_SECTIONS = {"model": ModelConfig, "data": DataConfig, "train": TrainConfig, "loss": LossWeights}


def _build(cls, values: dict, where: str):
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: expected a mapping, got {values!r}")
    types = {f.name: f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "") for f in dataclasses.fields(cls)}
    names = set(types)
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
    kwargs = {}
    for key, value in values.items():
        if where == "" and key in _SECTIONS:
            value = _build(_SECTIONS[key], value or {}, key)
        elif cls is DataConfig and key == "datasets":
            if not isinstance(value, list):
                raise ConfigError("data.datasets: expected a list of {name, weight, options}")
            value = [_build(DatasetEntry, v, f"data.datasets[{i}]") for i, v in enumerate(value)]
        kwargs[key] = _coerce(value, types[key], f"{where}.{key}".lstrip("."))
    return cls(**kwargs)


def _coerce(value, annotation: str, where: str):
    """YAML 1.1 reads 1e-3 as a string: numbers of float/int fields are converted (and checked)."""
    base = annotation.split("|")[0].strip()
    if value is None or base not in ("float", "int", "bool"):
        return value
    if base == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number, got {value!r}") from None
    if base == "int":
        if number != int(number):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(number)
    return number


def _set_dotted(tree: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = tree
    for key in keys[:-1]:
        if isinstance(node, list):
            node = node[int(key)]
            continue
        node = node.setdefault(key, {})
    if isinstance(node, list):
        node[int(keys[-1])] = value
    else:
        node[keys[-1]] = value


def load_config(path: str | Path | None = None, overrides: list[str] | tuple = (),
                roots: list[str] | tuple = ()) -> Config:
    """The YAML at `path` (or the defaults), then `overrides` ("train.lr=1e-3", values parsed as
    YAML), then `roots` ("got10k=/data/GOT-10k": sets options.root of every dataset of that name)."""
    tree: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"no config file {path}")
        tree = yaml.safe_load(path.read_text()) or {}
        if not isinstance(tree, dict):
            raise ConfigError(f"{path}: top level must be a mapping")
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not key=value")
        key, raw = item.split("=", 1)
        try:
            _set_dotted(tree, key.strip(), yaml.safe_load(raw))
        except (IndexError, ValueError, TypeError, AttributeError) as error:
            raise ConfigError(f"override {item!r}: {error}") from error
    config = _build(Config, tree, "")
    for item in roots:
        if "=" not in item:
            raise ConfigError(f"--root {item!r} is not NAME=PATH")
        name, root = item.split("=", 1)
        matching = [d for d in config.data.datasets if d.name == name]
        if not matching:
            raise ConfigError(f"--root {name}: no dataset of that name in data.datasets "
                              f"({', '.join(d.name for d in config.data.datasets) or 'none'})")
        for entry in matching:
            entry.options = {**entry.options, "root": root}
    validate(config)
    return config


def validate(config: Config) -> None:
    if config.mode not in ("prompt", "full"):
        raise ConfigError(f"mode must be 'prompt' or 'full', got {config.mode!r}")
    if config.train.amp_dtype not in ("float16", "bfloat16"):
        raise ConfigError(f"train.amp_dtype must be 'float16' or 'bfloat16', got {config.train.amp_dtype!r}")
    if config.train.schedule not in ("step", "cosine"):
        raise ConfigError(f"train.schedule must be 'step' or 'cosine', got {config.train.schedule!r}")
    for where, prerender in [("data.prerender", config.data.prerender)] + [
            (f"data.datasets[{i}].prerender", d.prerender) for i, d in enumerate(config.data.datasets) if d.prerender]:
        if prerender not in ("none", "jpeg", "raw"):
            raise ConfigError(f"{where} must be none, jpeg or raw, got {prerender!r}")
    if not config.data.datasets:
        raise ConfigError("data.datasets is empty: name at least one training set")
    if config.train.batch_size < 1 or config.data.samples_per_epoch < config.train.batch_size:
        raise ConfigError(f"need 1 <= train.batch_size ({config.train.batch_size}) <= data.samples_per_epoch "
                          f"({config.data.samples_per_epoch})")
