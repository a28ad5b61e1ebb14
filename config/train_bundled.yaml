# The bundled DPTracker-T (dptracker_core/assets/dptracker_t_bundled.pth; tools/train_bundled_model.sh).
# Full training, continued from the synthetic-city model, on real photographs and cut-outs moved by a
# UAV-like camera by day, dusk and night (dptracker_core.data.real_scenes + lowlight), mixed with the
# synthetic city. Image root: tools/fetch_image_sources.sh DIR, then --root real_scenes=DIR.
# Held out, never trained on: the package mate-backgrounds, tuxpaint's vehicles/ and people/ stamps,
# and the Debian packages python3-mecavideo, node-opencv and opencv-doc.
mode: full
seed: 11
device: auto
output_dir: /tmp/dptracker_bundled
model:
  variant: t
  pretrained: /tmp/dptracker_t_synthetic.pth   # the synthetic-city model; tools/train_bundled_model.sh puts it there
data:
  datasets:
    - name: real_scenes
      weight: 3
      prerender: none
      options:
        root: ~/.cache/dptracker/image_sources
        num_sequences: 200000
        seed: 0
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
    - name: synthetic
      weight: 1
      prerender: jpeg
      options:
        num_sequences: 100
        seed: 1000
        num_worlds: 25
        sequence: {width: 640, height: 480, num_frames: 100}
  samples_per_epoch: 3200
  max_gap: 50
  num_workers: 0
train:
  epochs: 7
  batch_size: 16
  lr: 3.0e-4
  weight_decay: 1.0e-4
  backbone_multiplier: 1.0
  schedule: cosine
  warmup_iters: 50
  min_lr_factor: 0.05
  grad_clip: 1.0
  cpu_bf16: true
  amp: true
  num_threads: 1
  max_minutes: 105
  checkpoint_every_minutes: 5
  keep_epoch_checkpoints: false
  log_every: 1
loss: {focal: 1.0, giou: 2.0, l1: 5.0, activeness: 50.0, activeness_target: 0.7, mine: 1.0e-4}
