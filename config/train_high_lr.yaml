# The bundled DPTracker-T continued at the bundled run's own peak learning rate (3e-4, where earlier
# continuations took 1e-4): the train_negatives.yaml mixture (real scenes 3 with region look-alikes,
# synthetic city 1), new scene seeds, 30-iteration warm-up, cosine to 5 % over 700 iterations (11,200
# pairs, about 70 minutes of one CPU thread in fp32), every epoch kept. Its cut-out twin for the
# bundled model's soup: scene.paste_probability 1.0, seed 52, scene seed 1820000; tools/train_bundled_model.sh
# runs both from the real-scene model (model.pretrained), as the bundled file is now their mean.
# Image root: --root real_scenes=DIR.
# Held out, never trained on: the package mate-backgrounds, tuxpaint's vehicles/ and people/ stamps,
# the photographs of the validation-only packages lomiri-wallpapers-16.04 and -20.04, and the Debian
# packages python3-mecavideo, node-opencv and opencv-doc.
mode: full
seed: 51
device: auto
output_dir: /tmp/dptracker_high_lr
model:
  variant: t
  pretrained: dptracker_core/assets/dptracker_t_bundled.pth
data:
  datasets:
    - name: real_scenes
      weight: 3
      prerender: none
      options:
        root: ~/.cache/dptracker/image_sources
        num_sequences: 200000
        seed: 1810000             # scene seeds no earlier run or evaluation set draws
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
        scene: {width: 640, height: 480, num_frames: 60, region_look_alike_probability: 0.8}
    - name: synthetic
      weight: 1
      prerender: jpeg
      options:
        num_sequences: 100
        seed: 1000
        num_worlds: 25
        sequence: {width: 640, height: 480, num_frames: 100}
  samples_per_epoch: 1600
  max_gap: 50
  num_workers: 0
train:
  epochs: 7
  batch_size: 16
  lr: 3.0e-4
  weight_decay: 1.0e-4
  backbone_multiplier: 1.0
  schedule: cosine
  warmup_iters: 30
  min_lr_factor: 0.05
  grad_clip: 1.0
  cpu_bf16: false
  amp: true
  num_threads: 1
  max_minutes: 95
  checkpoint_every_minutes: 5
  keep_epoch_checkpoints: true
  log_every: 1
loss: {focal: 1.0, giou: 2.0, l1: 5.0, activeness: 50.0, activeness_target: 0.7, mine: 1.0e-4}
