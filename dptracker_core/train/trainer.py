"""The training loop of DPTracker: one process or ``torchrun`` with DistributedDataParallel.

What trains (official ``lib/train/base_functions.py: get_optimizer_scheduler``):
- ``prompt`` mode: parameters whose name contains ``illu`` or ``view`` -- the illumination
  prompter, the view prompter (with its BatchNorms), and the PFI ``illublock``/``viewblock`` of
  blocks 2, 5, 8, 11. Everything else is frozen: patch embedding, ViT blocks, the T gates
  (``active_score_module``), the head, and T's MINE network ``global_stat_x`` (its name holds
  neither string, so the official code freezes it too and the MINE term only shapes the prompts
  through a fixed statistics network). One AdamW group.
- ``full`` mode: everything; two AdamW groups, backbone at ``lr * backbone_multiplier``.

Frozen BatchNorm statistics: the official trainer calls ``net.train(True)`` on the whole network,
so the frozen head's BatchNorms (``requires_grad=False`` does not stop it) keep updating their
running mean/variance from the training batches in prompt mode. So does this trainer, by default.
``train.frozen_modules_eval: true`` is the alternative: in prompt mode every module without a
trainable parameter is put back in eval mode after ``train()``, so the head's BatchNorm uses (and
keeps) the pretrained running statistics. The view prompter's BatchNorms train and update their
statistics either way.

Data order: item ``i`` of epoch ``e`` is fixed by ``(seed, e, i)`` (``TrackingPairDataset``);
iteration ``k`` of an epoch uses the global batch ``k*B .. k*B+B-1`` and rank ``r`` takes items
``r::world`` of it. DDP averages the gradients, so N processes with a local batch B/N follow the
same trajectory as one with B, up to float rounding -- with ``sync_bn`` (default) BatchNorms in
training use the global batch statistics (``SyncBatchNorm`` on CUDA; on CPU/gloo a small
all-reduce BatchNorm here), and the MINE term's mismatched pairs are formed within each rank's
local batch (as in the official code under DDP), so that term is not batch-split invariant.
The network has no dropout/drop-path (the official T config's DROP_PATH_RATE 0.1 is not
implemented by the network), so no other randomness enters a step.

Checkpoints: ``<output>/checkpoints/DPTracker<V>_ep%04d.pth.tar`` after every epoch and
``last.pth.tar`` (every epoch, every ``checkpoint_every_minutes`` and at the time box), written
atomically, official layout ``{'net', 'epoch', 'optimizer', 'scheduler', 'rng', ...}`` with plain
types and tensors only. ``resume`` restores model, optimizer, scheduler, AMP scaler, the RNG
states of torch/numpy/python of every rank, and the position in the epoch.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import multiprocessing
import os
import random
import shutil
import sys
import time
import typing
from contextlib import nullcontext
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from ..data.datasets import SequenceInfo, TrackingDataset
from ..data.pairs import ProcessingConfig, SamplingConfig, TrackingPairDataset, worker_seed
from ..data.registry import build_dataset
from ..model import build_model, load_checkpoint, save_checkpoint
from ..model.checkpoint import read_checkpoint
from ..tracker.tracker import TRACKER_SETTINGS_KEY
from .config import Config
from .losses import TrackingLoss

PROMPT_KEYS = ("illu", "view")   # official TRAIN_PROMPT rule: 'illu' in name or 'view' in name


# --------------------------------------------------------------------------- distributed

class DistEnv:
    def __init__(self):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))

    @property
    def distributed(self) -> bool:
        return self.world > 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: torch.device) -> DistEnv:
    env = DistEnv()
    if env.distributed and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return env


def pick_device(name: str, env: DistEnv) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        torch.cuda.set_device(env.local_rank)
        return torch.device("cuda", env.local_rank)
    return torch.device(name)


class AllReduceBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics span all ranks (SyncBatchNorm for CPU/gloo): sums and
    squared sums are all-reduced with autograd, so gradients flow across ranks as in SyncBatchNorm."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce
        channels = x.shape[1]
        xf = x.float()
        count = torch.tensor([x.numel() / channels], dtype=torch.float32, device=x.device)
        stats = torch.cat([xf.sum((0, 2, 3)), (xf * xf).sum((0, 2, 3)), count])
        stats = all_reduce(stats)
        n = stats[-1]
        mean = stats[:channels] / n
        var = (stats[channels:2 * channels] / n - mean * mean).clamp(min=0)
        with torch.no_grad():
            self.num_batches_tracked += 1
            momentum = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
            self.running_mean.mul_(1 - momentum).add_(momentum * mean.detach())
            self.running_var.mul_(1 - momentum).add_(momentum * var.detach() * n / (n - 1).clamp(min=1))
        y = (xf - mean[None, :, None, None]) * torch.rsqrt(var[None, :, None, None] + self.eps)
        if self.affine:
            y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y.to(x.dtype)


def synchronize_batchnorm(net: nn.Module, device: torch.device) -> nn.Module:
    if device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(net)
    for module in net.modules():
        if type(module) is nn.BatchNorm2d:
            module.__class__ = AllReduceBatchNorm2d   # same parameters and buffers, same state_dict
    return net


# --------------------------------------------------------------------------- data

def _render_sequence(source: TrackingDataset, seq_id: int, encoding: str, quality: int) -> tuple:
    """(SequenceInfo, frames) of one sequence, frames JPEG-encoded or as arrays."""
    info = source.sequence_info(seq_id)
    frames = []
    for frame_id in range(len(info.boxes)):
        frame = source.load_frame(seq_id, frame_id)
        if encoding == "jpeg":
            ok, data = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR),
                                    [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                raise RuntimeError(f"JPEG encoding failed for {source.name} sequence {seq_id}")
            frame = data
        frames.append(frame)
    return SequenceInfo(np.asarray(info.boxes), np.asarray(info.visible)), frames


_pool_source = None   # the dataset a prerendering pool's forked processes render from


def _render_in_pool(job: tuple) -> tuple:
    return _render_sequence(_pool_source, *job)


class PrerenderedDataset(TrackingDataset):
    """Every frame of `source` read/rendered once and kept in memory (JPEG bytes or arrays), so
    that pairs cost a decode instead of a render (the synthetic generator takes ~20 ms a frame).
    ``workers`` > 1 renders the sequences in that many forked processes (the same frames)."""

    def __init__(self, source: TrackingDataset, encoding: str = "jpeg", quality: int = 92, log=None,
                 workers: int = 0):
        self.name = source.name
        self.is_video = source.is_video
        self._names = source.sequence_names()
        self._infos = []
        self._frames = []
        self.encoding = encoding
        start = time.time()
        if workers > 1:
            global _pool_source
            _pool_source = source   # forked processes inherit it; only sequence ids are sent
            try:
                with multiprocessing.get_context("fork").Pool(workers) as pool:
                    rendered = pool.map(_render_in_pool, [(k, encoding, quality) for k in range(len(source))])
            finally:
                _pool_source = None
            self._infos = [info for info, _ in rendered]
            self._frames = [frames for _, frames in rendered]
            if log:
                log(f"prerendered {len(source)} {self.name} sequences in {workers} processes "
                    f"({time.time() - start:.0f} s)")
            return
        for seq_id in range(len(source)):
            info, frames = _render_sequence(source, seq_id, encoding, quality)
            self._infos.append(info)
            self._frames.append(frames)
            if log and (seq_id + 1) % 10 == 0:
                log(f"prerendered {seq_id + 1}/{len(source)} {self.name} sequences ({time.time() - start:.0f} s)")

    def sequence_names(self) -> list[str]:
        return self._names

    def sequence_info(self, seq_id: int) -> SequenceInfo:
        return self._infos[seq_id]

    def load_frame(self, seq_id: int, frame_id: int) -> np.ndarray:
        frame = self._frames[seq_id][frame_id]
        if self.encoding == "jpeg":
            return cv2.cvtColor(cv2.imdecode(frame, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        return frame


def build_pair_dataset(config: Config, log=None) -> TrackingPairDataset:
    from ..synthetic import NightSequenceConfig
    datasets, weights = [], []
    for entry in config.data.datasets:
        options = dict(entry.options)
        if entry.name == "synthetic" and isinstance(options.get("sequence"), dict):
            options["sequence"] = NightSequenceConfig(**{k: tuple(v) if isinstance(v, list) else v
                                                         for k, v in options["sequence"].items()})
        dataset = build_dataset(entry.name, **options)
        prerender = entry.prerender or config.data.prerender
        if prerender != "none":
            dataset = PrerenderedDataset(dataset, prerender, log=log, workers=config.data.prerender_workers)
        datasets.append(dataset)
        weights.append(entry.weight)
    sampling = SamplingConfig(samples_per_epoch=config.data.samples_per_epoch, max_gap=config.data.max_gap,
                              min_sequence_length=config.data.min_sequence_length,
                              min_visible_frames=config.data.min_visible_frames)
    return TrackingPairDataset(datasets, weights, sampling=sampling, processing=pair_processing(config),
                               seed=config.seed)


def pair_processing(config: Config) -> ProcessingConfig:
    """OSTrack's pair processing with the configured search-crop jitter."""
    search = dataclasses.replace(ProcessingConfig().search, center_jitter=config.data.search_center_jitter,
                                 scale_jitter=config.data.search_scale_jitter)
    return ProcessingConfig(search=search)


class RankBatchSampler(torch.utils.data.Sampler):
    """Iteration k of an epoch: this rank's share r::world of global batch k (indices kB .. kB+B-1)."""

    def __init__(self, global_batch: int, iterations: int, rank: int, world: int, start: int = 0):
        if global_batch % world:
            raise ValueError(f"global batch {global_batch} is not divisible by {world} processes")
        self.global_batch, self.iterations, self.rank, self.world, self.start = \
            global_batch, iterations, rank, world, start

    def __len__(self) -> int:
        return self.iterations - self.start

    def __iter__(self):
        for k in range(self.start, self.iterations):
            yield list(range(k * self.global_batch + self.rank, (k + 1) * self.global_batch, self.world))


# --------------------------------------------------------------------------- model, optimizer

def initialise(net: nn.Module, init: str = "default", score_bias: float | None = None) -> None:
    """From-scratch initialisation choices (the official runs start from pretrained weights)."""
    if init == "vit":
        for module in net.backbone.modules():
            if isinstance(module, nn.Linear):
                nn.init.trunc_normal_(module.weight, std=0.02)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
            elif isinstance(module, nn.LayerNorm):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)
    elif init != "default":
        raise ValueError(f"model.init must be 'default' or 'vit', got {init!r}")
    if score_bias is not None:
        with torch.no_grad():
            net.box_head.conv5_ctr.bias.fill_(score_bias)


def trainable_names(net: nn.Module, mode: str) -> list[str]:
    if mode == "full":
        return [n for n, _ in net.named_parameters()]
    return [n for n, _ in net.named_parameters() if any(k in n for k in PROMPT_KEYS)]


def configure_trainable(net: nn.Module, mode: str) -> list[str]:
    names = set(trainable_names(net, mode))
    if not names:
        raise ValueError(f"mode {mode!r}: the network has no parameters to train")
    for name, parameter in net.named_parameters():
        parameter.requires_grad_(name in names)
    return sorted(names)


def set_train_mode(net: nn.Module, mode: str, frozen_modules_eval: bool = False) -> None:
    """net.train() as the official trainer; with ``frozen_modules_eval`` (prompt mode) the modules
    without a trainable parameter go back to eval mode: see the module docstring."""
    net.train()
    if mode == "prompt" and frozen_modules_eval:
        for module in net.modules():
            params = list(module.parameters())
            if params and not any(p.requires_grad for p in params):
                module.eval()


def build_optimizer(net: nn.Module, config: Config) -> torch.optim.Optimizer:
    train = config.train
    if config.mode == "prompt":
        groups = [{"params": [p for p in net.parameters() if p.requires_grad]}]
    else:
        named = [(n, p) for n, p in net.named_parameters() if p.requires_grad]
        groups = [{"params": [p for n, p in named if "backbone" not in n]},
                  {"params": [p for n, p in named if "backbone" in n], "lr": train.lr * train.backbone_multiplier}]
    return torch.optim.AdamW(groups, lr=train.lr, weight_decay=train.weight_decay)


def lr_factor(step: int, config: Config, iterations_per_epoch: int) -> float:
    """Learning-rate factor at optimizer step `step` (0-based), stepped every iteration."""
    train = config.train
    warm = min(1.0, (step + 1) / train.warmup_iters) if train.warmup_iters > 0 else 1.0
    if train.schedule == "step":   # official StepLR(LR_DROP_EPOCH), gamma 0.1, stepped per epoch
        return warm * (train.lr_drop_factor ** (step // iterations_per_epoch // train.lr_drop_epoch))
    total = max(1, train.epochs * iterations_per_epoch - train.warmup_iters)
    progress = min(1.0, max(0, step - train.warmup_iters) / total)
    return warm * (train.min_lr_factor + (1 - train.min_lr_factor) * 0.5 * (1 + math.cos(math.pi * progress)))


class TrainingStep(nn.Module):
    """Network forward and loss in one module, so that DDP sees every parameter used, the MINE
    network included (it runs inside the loss)."""

    def __init__(self, net: nn.Module, loss: TrackingLoss, autocast):
        super().__init__()
        self.net = net
        self.loss = loss
        self.autocast = autocast

    def forward(self, batch: dict):
        template, search = batch["template_images"], batch["search_images"]
        mask = self.net.ce_template_mask(template.shape[0], template.device)
        with self.autocast():
            outputs = self.net(template, search, mask)
        outputs = {k: (v.float() if torch.is_tensor(v) and v.is_floating_point() else
                       [t.float() for t in v] if k == "probs_active" else v) for k, v in outputs.items()}
        return self.loss(outputs, batch)


# --------------------------------------------------------------------------- RNG, checkpoints

def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


def rng_state(device: torch.device) -> dict:
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    state = {"torch": torch.get_rng_state(), "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), int(pos),
                                                     int(has_gauss), float(gauss)],
             "python": _plain(random.getstate())}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def _plain(value):
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def set_rng_state(state: dict, device: torch.device) -> None:
    torch.set_rng_state(state["torch"])
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    random.setstate(_tuples(state["python"]))
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


def gather_objects(value, env: DistEnv) -> list:
    if not env.distributed:
        return [value]
    out = [None] * env.world
    dist.all_gather_object(out, value)
    return out


# --------------------------------------------------------------------------- the loop

class Trainer:
    def __init__(self, config: Config, log_stream=sys.stdout):
        self.config = config
        self.log_stream = log_stream
        self.env = DistEnv()
        self.device = pick_device(config.device, self.env)
        self.env = setup_distributed(self.device)
        if config.train.num_threads > 0:
            torch.set_num_threads(config.train.num_threads)
        self.output = Path(config.output_dir)
        self.checkpoint_dir = self.output / "checkpoints"
        if self.env.main:
            self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        seed_everything(config.seed + self.env.rank)   # per-rank seeding

        flags = dict(config.model.flags)
        net = build_model(config.model.variant, **flags)
        initialise(net, config.model.init, config.model.score_bias)
        if config.model.pretrained:
            load_checkpoint(net, config.model.pretrained, strict=False)
        elif config.mode == "prompt":
            self.log("warning: prompt mode without model.pretrained tunes prompts on a randomly initialised tracker")
        self.trainable = configure_trainable(net, config.mode)
        net.to(self.device)
        if self.env.distributed and config.train.sync_bn:
            net = synchronize_batchnorm(net, self.device)
        self.net = net
        stat_net = getattr(net, "global_stat_x", None) if net.config.mine else None
        loss = TrackingLoss(config.loss, statistics_network=stat_net,
                            template_grid=net.config.template_grid, search_grid=net.config.search_grid)
        self.use_amp = config.train.amp and self.device.type == "cuda"
        if self.use_amp:
            amp_dtype = getattr(torch, config.train.amp_dtype)
            autocast = lambda: torch.autocast("cuda", dtype=amp_dtype)
        elif config.train.cpu_bf16 and self.device.type == "cpu":
            autocast = lambda: torch.autocast("cpu", dtype=torch.bfloat16)
        else:
            autocast = nullcontext
        self.step_module = TrainingStep(net, loss, autocast)
        if self.env.distributed:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.model = nn.parallel.DistributedDataParallel(self.step_module, device_ids=ids,
                                                             find_unused_parameters=True)
        else:
            self.model = self.step_module
        self.optimizer = build_optimizer(net, config)
        self.dataset = build_pair_dataset(config, log=self.log if self.env.main else None)
        self.iterations_per_epoch = config.data.samples_per_epoch // config.train.batch_size
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda step: lr_factor(step, config, self.iterations_per_epoch))
        # bf16 has fp32's exponent range: its gradients need no loss scaling.
        self.scaler = torch.amp.GradScaler("cuda") if self.use_amp and config.train.amp_dtype == "float16" else None
        self.epoch = 0          # epochs completed
        self.iteration = 0      # iterations completed in the current epoch
        self.global_step = 0
        self.resume_from(config.resume)

    # -- helpers
    def log(self, message: str) -> None:
        if self.env.main:
            print(f"[train {time.strftime('%H:%M:%S')}] {message}", file=self.log_stream, flush=True)

    @property
    def net_type(self) -> str:
        return f"DPTracker{self.net.config.name.upper()}"

    def checkpoint_state(self) -> dict:
        return {"epoch": self.epoch, "iteration": self.iteration, "global_step": self.global_step,
                "net_type": self.net_type, "mode": self.config.mode,
                "optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
                "scaler": self.scaler.state_dict() if self.scaler else None,
                "rng": gather_objects(rng_state(self.device), self.env), "world_size": self.env.world,
                "config": self.config.to_dict()}

    def save(self, epoch_file: bool) -> None:
        state = self.checkpoint_state()   # every rank takes part in the RNG gather
        if self.env.main:
            last = self.checkpoint_dir / "last.pth.tar"
            save_checkpoint(last, self.net, **state)
            if epoch_file and self.config.train.keep_epoch_checkpoints:
                # The epoch's file is the same bytes: a second name for them, not a second write
                # (the next save of last.pth.tar replaces that name with a new file).
                epoch = self.checkpoint_dir / f"{self.net_type}_ep{self.epoch:04d}.pth.tar"
                epoch.unlink(missing_ok=True)
                try:
                    os.link(last, epoch)
                except OSError:   # a file system without hard links
                    shutil.copyfile(last, epoch)
        if self.env.distributed:
            dist.barrier()

    def resume_from(self, resume: str | None) -> None:
        if not resume:
            return
        path = self.checkpoint_dir / "last.pth.tar" if resume == "auto" else Path(resume)
        if not path.is_file():
            if resume == "auto":
                return
            raise FileNotFoundError(f"resume: no checkpoint {path}")
        checkpoint = read_checkpoint(path)
        self.net.load_state_dict(checkpoint["net"])
        self.optimizer.load_state_dict(checkpoint["optimizer"])
        self.scheduler.load_state_dict(checkpoint["scheduler"])
        if self.scaler and checkpoint.get("scaler"):
            self.scaler.load_state_dict(checkpoint["scaler"])
        self.epoch, self.iteration = int(checkpoint["epoch"]), int(checkpoint["iteration"])
        self.global_step = int(checkpoint["global_step"])
        states = checkpoint.get("rng") or []
        if len(states) == self.env.world:
            set_rng_state(states[self.env.rank], self.device)
        else:
            self.log(f"resume: checkpoint has RNG states of {len(states)} ranks, this run has "
                     f"{self.env.world}; reseeding")
            seed_everything(self.config.seed + self.env.rank + 1000 * self.global_step)
        self.log(f"resumed from {path}: epoch {self.epoch}, iteration {self.iteration}, step {self.global_step}")
        self._truncate_log()

    def _truncate_log(self) -> None:
        """Drop CSV rows written after the checkpoint we resume from."""
        path = self.output / "log.csv"
        if not self.env.main or not path.is_file():
            return
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        if not rows:
            return
        step = rows[0].index("global_step")
        kept = [rows[0]] + [r for r in rows[1:] if int(r[step]) <= self.global_step]
        with open(path, "w", newline="") as f:
            csv.writer(f).writerows(kept)

    def _write_row(self, row: dict) -> None:
        path = self.output / "log.csv"
        new = not path.is_file()
        with open(path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)

    def _reduce(self, status: dict) -> dict:
        if not self.env.distributed:
            return status
        keys = sorted(status)
        values = torch.tensor([status[k] for k in keys], dtype=torch.float64)
        dist.all_reduce(values)
        return {k: float(v) / self.env.world for k, v in zip(keys, values, strict=True)}

    def _to_device(self, batch: dict) -> dict:
        return {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}

    def train_step(self, batch: dict) -> dict:
        self.optimizer.zero_grad(set_to_none=True)
        lr = self.optimizer.param_groups[0]["lr"]
        loss, status = self.model(self._to_device(batch))
        if not torch.isfinite(loss):
            raise FloatingPointError(f"non-finite loss at step {self.global_step}: {status}")
        clip = self.config.train.grad_clip
        params = [p for p in self.net.parameters() if p.requires_grad]
        if self.scaler:
            self.scaler.scale(loss).backward()
            if clip > 0:
                self.scaler.unscale_(self.optimizer)
                status["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(params, clip))
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            loss.backward()
            if clip > 0:
                status["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(params, clip))
            self.optimizer.step()
        self.scheduler.step()
        status["lr"] = lr
        return status

    def run(self) -> dict:
        config = self.config
        train = config.train
        start = time.time()
        last_checkpoint = start
        local_batch = train.batch_size // self.env.world
        self.log(f"{self.net_type} mode={config.mode} world={self.env.world} device={self.device} "
                 f"global batch {train.batch_size} (local {local_batch}), {self.iterations_per_epoch} it/epoch, "
                 f"{sum(p.numel() for p in self.net.parameters() if p.requires_grad):,} trainable parameters")
        stopped = False
        summary = {}
        nw = config.data.num_workers
        while self.epoch < train.epochs and not stopped:
            self.dataset.set_epoch(self.epoch)
            sampler = RankBatchSampler(train.batch_size, self.iterations_per_epoch, self.env.rank,
                                       self.env.world, start=self.iteration)
            loader = torch.utils.data.DataLoader(
                self.dataset, batch_sampler=sampler, num_workers=nw,
                worker_init_fn=(lambda w: seed_everything(worker_seed(config.seed, self.env.rank, w, nw)))
                if nw else None)
            set_train_mode(self.net, config.mode, config.train.frozen_modules_eval)
            bar = None
            if self.env.main and train.progress:
                from tqdm import tqdm
                bar = tqdm(total=self.iterations_per_epoch, initial=self.iteration, desc=f"epoch {self.epoch + 1}",
                           file=self.log_stream, mininterval=1.0 if getattr(self.log_stream, 'isatty', lambda: False)() else 30.0,
                           dynamic_ncols=True)
            tick = time.time()
            for batch in loader:
                status = self._reduce(self.train_step(batch))
                self.iteration += 1
                self.global_step += 1
                now = time.time()
                rate = train.batch_size / max(now - tick, 1e-9)
                tick = now
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{status['loss/total']:.3f}", iou=f"{status['iou']:.3f}", refresh=False)
                if self.env.main and self.global_step % train.log_every == 0:
                    self._write_row({"epoch": self.epoch + 1, "iteration": self.iteration,
                                     "global_step": self.global_step, "lr": status.pop("lr"),
                                     "elapsed_s": round(now - start, 2), "samples_per_s": round(rate, 3),
                                     **{k: repr(v) for k, v in status.items()}})
                summary = status
                out_of_time = train.max_minutes > 0 and now - start > 60 * train.max_minutes
                if self.env.distributed:   # every rank stops at the same step
                    flag = torch.tensor([float(out_of_time)])
                    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                    out_of_time = bool(flag.item())
                if out_of_time:
                    stopped = True
                    break
                periodic = train.checkpoint_every_minutes > 0 and now - last_checkpoint > 60 * train.checkpoint_every_minutes
                if self.env.distributed:
                    flag = torch.tensor([float(periodic)])
                    dist.broadcast(flag, 0)
                    periodic = bool(flag.item())
                if periodic and self.iteration < self.iterations_per_epoch:
                    self.save(epoch_file=False)
                    last_checkpoint = time.time()
            if bar is not None:
                bar.close()
            if self.iteration >= self.iterations_per_epoch:
                self.epoch += 1
                self.iteration = 0
                self.save(epoch_file=True)
                last_checkpoint = time.time()
                self.log(f"epoch {self.epoch} done at step {self.global_step}: " +
                         ", ".join(f"{k}={v:.4f}" for k, v in summary.items()))
        if stopped:
            self.save(epoch_file=False)
            self.log(f"time box of {train.max_minutes} min reached at epoch {self.epoch + 1} iteration "
                     f"{self.iteration} (step {self.global_step}); checkpoint written")
        return {"epoch": self.epoch, "iteration": self.iteration, "global_step": self.global_step,
                "stopped_by_time": stopped, **summary}

    def close(self) -> None:
        if self.env.distributed and dist.is_initialized():
            dist.destroy_process_group()

    def leave_distributed_run(self) -> typing.NoReturn:
        """End a finished torchrun worker: wait for every rank, then exit at once (status 0) without
        the interpreter's teardown, in which gloo's threads can abort a process whose run has
        completed (std::terminate on a joinable thread, now and then on a loaded machine)."""
        dist.barrier()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


def export_inference_weights(checkpoint: str | os.PathLike | list, output: str | os.PathLike, variant: str = "t",
                             dtype: torch.dtype = torch.float16, tracker: dict | None = None) -> dict:
    """A training checkpoint -> an inference file: {'net': state dict without the MINE network, in
    `dtype`}, loadable with load_checkpoint(build_model(variant, mine=False), output). ``tracker``:
    the flat tracker settings the weights were validated with (``tracker.tracker_settings_from_flat``),
    stored for ``Tracker.from_checkpoint``.
    A list of checkpoints (say the last epochs of one run) gives their averaged weights, stochastic
    weight averaging's equal-weight mean; the metadata is the last one's, with ``averaged_from``."""
    checkpoints = [checkpoint] if isinstance(checkpoint, (str, os.PathLike)) else list(checkpoint)
    if not checkpoints:
        raise ValueError("export_inference_weights: no checkpoint given")
    net = build_model(variant, mine=False)
    average = torch.optim.swa_utils.AveragedModel(net, use_buffers=True)
    for path in checkpoints:
        state = load_checkpoint(net, path)   # strict: drops global_stat_x.*, checks every other key
        average.update_parameters(net)
    weights = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in average.module.state_dict().items()}
    meta = {k: state[k] for k in ("epoch", "iteration", "global_step", "net_type", "mode") if k in state}
    if len(checkpoints) > 1:
        meta["averaged_from"] = [Path(path).name for path in checkpoints]
    if tracker:
        meta[TRACKER_SETTINGS_KEY] = dict(tracker)
    holder = nn.Module()
    holder.state_dict = lambda: weights   # save_checkpoint writes holder.state_dict()
    save_checkpoint(output, holder, **meta)
    return meta
