# A continuation of the bundled DPTracker-T that teaches the size head to measure the target: the
# search crop's box jitter is widened (scale 0.4 log-normal against OSTrack's 0.25), because the
# bundled model's size follows the crop's prior (its box scales with the search crop by 0.6-0.9 where
# it should not at all; docs/model-card.md), so a size error never corrects itself. Real scenes only,
# the bundled model's training sources, the default look-alikes; a low learning rate, cosine to 5 %.
# Image root: --root real_scenes=DIR.
# Held out, never trained on: the package mate-backgrounds, tuxpaint's vehicles/ and people/ stamps,
# and the Debian packages python3-mecavideo, node-opencv and opencv-doc.
mode: full
seed: 29
device: auto
output_dir: /tmp/dptracker_scale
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
        seed: 400000              # scene seeds no earlier run (0 .. 199999, 300000 ..) drew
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
  epochs: 5
  batch_size: 16
  lr: 1.0e-4
  weight_decay: 1.0e-4
  backbone_multiplier: 1.0
  schedule: cosine
  warmup_iters: 20
  min_lr_factor: 0.05
  grad_clip: 1.0
  cpu_bf16: false
  amp: true
  num_threads: 1
  max_minutes: 100
  checkpoint_every_minutes: 5
  keep_epoch_checkpoints: false
  log_every: 1
loss: {focal: 1.0, giou: 2.0, l1: 5.0, activeness: 50.0, activeness_target: 0.7, mine: 1.0e-4}
