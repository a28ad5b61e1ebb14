# A continuation of the bundled DPTracker-T that teaches the size head to measure the target while
# the features stay put: the search crop's scale jitter widened to 0.4 (as config/train_scale.yaml),
# but the backbone at a tenth of the head's learning rate (OSTrack's own ratio), because the full-rate
# continuations fitted the training photographs better without tracking unseen ones better
# (docs/model-card.md). Real scenes only, the training sources, new scene seeds.
# Image root: --root real_scenes=DIR.
# Held out, never trained on: the package mate-backgrounds, tuxpaint's vehicles/ and people/ stamps,
# the photographs of the validation-only packages lomiri-wallpapers-16.04 and -20.04, and the Debian
# packages python3-mecavideo, node-opencv and opencv-doc.
mode: full
seed: 41
device: auto
output_dir: /tmp/dptracker_head
model:
  variant: t
  pretrained: dptracker_core/assets/dptracker_t_bundled.pth
data:
  datasets:
    - name: real_scenes
      weight: 1
      prerender: none
      options:
        root: ~/.cache/dptracker/image_sources
        num_sequences: 200000
        seed: 250000              # scene seeds no evaluation set draws
        backgrounds:
          - plasma-workspace-wallpapers/usr/share/wallpapers/*/contents/images/*
          - gnome-backgrounds/usr/share/backgrounds/gnome/*
          - lomiri-wallpapers/usr/share/backgrounds/*
          - ukui-wallpapers/usr/share/backgrounds/*
        objects:
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/animals/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/clothes/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/food/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/hobbies/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/household/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/medical/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/military/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/naturalforces/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/plants/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/seasonal/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/space/**/*.png
          - tuxpaint-stamps-default/usr/share/tuxpaint/stamps/sports/**/*.png
        scene: {width: 640, height: 480, num_frames: 60}
  samples_per_epoch: 1600
  max_gap: 50
  search_scale_jitter: 0.4
  num_workers: 0
train:
  epochs: 4
  batch_size: 16
  lr: 1.0e-4
  weight_decay: 1.0e-4
  backbone_multiplier: 0.1
  schedule: cosine
  warmup_iters: 20
  min_lr_factor: 0.05
  grad_clip: 1.0
  cpu_bf16: false
  amp: true
  num_threads: 1
  max_minutes: 70
  checkpoint_every_minutes: 5
  keep_epoch_checkpoints: false
  log_every: 1
loss: {focal: 1.0, giou: 2.0, l1: 5.0, activeness: 50.0, activeness_target: 0.7, mine: 1.0e-4}
