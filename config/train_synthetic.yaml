# DPTracker-T trained from scratch on the synthetic night generator: the bundled default model
# (shipped as dptracker_core/assets/dptracker_t_synthetic.pth until commit 3edc18c; now the starting point of
# the bundled model, see tools/train_bundled_model.sh).
# No pretrained weights exist offline, so this is full training with a from-scratch recipe:
# ViT init, centre-score prior bias, warm-up + cosine at a higher lr, backbone at the full lr,
# bfloat16 autocast on the CPU, frames pre-rendered once into memory as JPEG.
# Training seeds: synthetic sequences 1000..1099 (held-out evaluation uses seeds >= 90000).
mode: full
seed: 7
device: auto
output_dir: /tmp/dptracker_synthetic
model:
  variant: t
  init: vit
  score_bias: -2.19
data:
  datasets:
    - name: synthetic
      weight: 1
      options:
        num_sequences: 100
        seed: 1000
        num_worlds: 25
        sequence: {width: 640, height: 480, num_frames: 100}
  samples_per_epoch: 1600
  max_gap: 100
  prerender: jpeg
  num_workers: 0
train:
  epochs: 8
  batch_size: 16
  lr: 6.0e-4
  weight_decay: 1.0e-4
  backbone_multiplier: 1.0
  schedule: cosine
  warmup_iters: 100
  min_lr_factor: 0.05
  grad_clip: 1.0
  cpu_bf16: true
  amp: true
  num_threads: 1
  max_minutes: 56
  checkpoint_every_minutes: 5
  keep_epoch_checkpoints: false
  log_every: 1
loss: {focal: 1.0, giou: 2.0, l1: 5.0, activeness: 50.0, activeness_target: 0.7, mine: 1.0e-4}
