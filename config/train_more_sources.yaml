# The bundled DPTracker-T continued on more real appearance: the train_high_lr.yaml recipe (lr 3e-4,
# 30-iteration warm-up, cosine to 5 %, the region look-alike mixture 3:1 with the synthetic city) with
# two more Debian packages among the training sources: GCompris's photographs (tools, fishes, monuments,
# animals, instruments, landscapes: backgrounds and photo-region targets) and its drawn word pictures,
# and Battle for Wesnoth's painted portraits (people and creatures: cut-outs). The cosine runs over 700
# iterations (11,200 pairs), every epoch kept; the 82-minute time box stopped it at iteration 618 on one
# AMD EPYC thread in fp32 (2.0 pairs/s). Its cut-out twin for a soup: scene.paste_probability 1.0,
# seed 72, scene seed 1860000, train.max_minutes 78. Image root: --root real_scenes=DIR.
# Held out, never trained on: the package mate-backgrounds, tuxpaint's vehicles/ and people/ stamps,
# the photographs of the validation-only packages lomiri-wallpapers-16.04 and -20.04, and the Debian
# packages python3-mecavideo, node-opencv and opencv-doc.
mode: full
seed: 71
device: auto
output_dir: /tmp/dptracker_more_sources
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
        seed: 1850000             # scene seeds no earlier run or evaluation set draws
        backgrounds:
          - plasma-workspace-wallpapers/usr/share/wallpapers/*/contents/images/*
          - gnome-backgrounds/usr/share/backgrounds/gnome/*
          - lomiri-wallpapers/usr/share/backgrounds/*
          - ukui-wallpapers/usr/share/backgrounds/*
          - gcompris-qt-data/rcc/categorization/**/images/fishes/*.webp
          - gcompris-qt-data/rcc/categorization/**/images/monuments/*.webp
          - gcompris-qt-data/rcc/categorization/**/images/others/*.webp
          - gcompris-qt-data/rcc/categorization/**/images/renewable/*.webp
          - gcompris-qt-data/rcc/categorization/**/images/tools/*.webp
          - gcompris-qt-data/rcc/erase/**/*.webp
          - gcompris-qt-data/rcc/explore_farm_animals/**/*.webp
          - gcompris-qt-data/rcc/explore_monuments/**/*.webp
          - gcompris-qt-data/rcc/explore_world_animals/**/*.webp
          - gcompris-qt-data/rcc/explore_world_music/**/*.webp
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
          - gcompris-qt-data/rcc/lang/**/words_sample/*.webp
          - wesnoth-1.16-data/usr/share/games/wesnoth/1.16/data/core/images/portraits/**/*.png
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
  max_minutes: 82
  checkpoint_every_minutes: 5
  keep_epoch_checkpoints: true
  log_every: 1
loss: {focal: 1.0, giou: 2.0, l1: 5.0, activeness: 50.0, activeness_target: 0.7, mine: 1.0e-4}
