"""Held-out evaluation of the bundled model against OpenCV CSRT, KCF and a static box, in one run.

    dptracker-eval-bundled [--checkpoint PATH ...] [--image-root DIR] [--work DIR]
    python -m dptracker_core.eval.bundled ...

Three sets and one on request, none of which training ever saw (see docs/model-card.md):
- ``RealDay``: real photographs and cut-outs held out by source (the Debian package mate-backgrounds
  and Tux Paint's vehicles/ and people/ stamps; tools/fetch_image_sources.sh downloads them) filmed by
  the scene generator's moving camera in daylight. Ground truth: the generator's exact boxes (the
  tight box of the cut-out's outline, or of the region of the photograph, in each frame).
- ``RealNight``: the same frames darkened by a fixed rule that is not the training's night pipeline
  (sRGB values to the power 2.2, times 0.35, plus Gaussian noise of sigma 4 grey levels).
- ``Distractor``: dptracker_core.eval.distractor_scenes, a generator no training set uses (a
  textured target and a look-alike distractor over a dark noisy background).
- ``Gone``, only when --sets names it: RealDay's sources filmed by dptracker_core.eval.gone_scenes (the
  target is absent for 1-3 s, ground truth 0,0,0,0, and comes back outside the search region).
Sequences are written in the UAVDark135 layout and scored by dptracker_core.eval (one-pass,
pysot metrics); the sets, results, reports and a per-sequence table (``summary.md``, with the ROC AUC
of the peak score as a classifier of on-target frames: dptracker_core.eval.confidence) go under --work.
With --gate, the accuracy gate goes to ``<checkpoint>.gate.json`` (dptracker_core.tracker.paths reads it).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..assets import bundled_checkpoint
from ..environment import cache_root, cpu_description

# The source tree's training config of the bundled model (the validation sets film its sources).
TRAINING_CONFIG = Path(__file__).resolve().parents[2] / "config" / "train_bundled.yaml"

HELD_OUT_BACKGROUNDS = ("mate-backgrounds/usr/share/backgrounds/mate/nature/*",)
HELD_OUT_OBJECTS = ("tuxpaint-stamps-default/usr/share/tuxpaint/stamps/vehicles/**/*.png",
                    "tuxpaint-stamps-default/usr/share/tuxpaint/stamps/people/**/*.png")
REAL_SEEDS = range(500000, 500016)        # training draws seeds 0 .. 199999
DISTRACTOR_SEEDS = range(700000, 700008)
VALIDATION_SEEDS = range(600000, 600016)  # on the training sources: for choosing tracker settings
DEFORM_SEEDS = range(610000, 610016)      # the same, every target a cut-out that deforms
# Photographs that neither training nor the held-out sets use: validation held out by source, so that
# a model which fits the training photographs better does not score better for that alone.
VALIDATION_BACKGROUNDS = ("lomiri-wallpapers-16.04/usr/share/backgrounds/*",
                          "lomiri-wallpapers-20.04/usr/share/backgrounds/*")
PHOTO_SEEDS = range(620000, 620016)
# The product's own footage: the night generator's flights (the demos'), each over a city of its own;
# its training sequences use seeds 1000..1099 and cities 1000..1024.
FLIGHT_SEEDS = range(630000, 630016)
# Targets that disappear and come back elsewhere (dptracker_core.eval.gone_scenes), by day with look-alikes:
# on the training sources (ValGone) and on the held-out ones (Gone).
VAL_GONE_SEEDS = range(640000, 640016)
GONE_SEEDS = range(710000, 710016)
# Targets up to 80 px (square root of the area) at the start, not 110: a frame must have room for the
# target to come back outside the search region (4 times that) around where it vanished.
GONE_SCENE = {"distractor_probability": 1.0, "region_look_alike_probability": 1.0, "target_size": (14.0, 80.0)}
# Sets written and run only when --sets names them.
ON_REQUEST_SETS = ("ValGone", "Gone")
# Each run's sets and their sizes in sequences.
HELD_OUT_SETS = {"RealDay": len(REAL_SEEDS), "RealNight": len(REAL_SEEDS), "Distractor": len(DISTRACTOR_SEEDS),
                 "Gone": len(GONE_SEEDS)}
VALIDATION_SETS = {"ValDay": len(VALIDATION_SEEDS), "ValNight": len(VALIDATION_SEEDS), "ValDeform": len(DEFORM_SEEDS),
                   "ValPhotoDay": len(PHOTO_SEEDS), "ValPhotoNight": len(PHOTO_SEEDS), "ValFlight": len(FLIGHT_SEEDS),
                   "ValGone": len(VAL_GONE_SEEDS)}
DEFORM_AMPLITUDE = 0.35


@dataclass
class ClipSequence:
    """What write_uavdark_layout needs: a name, frames to iterate and boxes."""

    name: str
    frames: list
    boxes: np.ndarray

    def __iter__(self):
        return iter(self.frames)


def darken(frame: np.ndarray, seed: int) -> np.ndarray:
    """The fixed night rule of the RealNight set (not the training's low-light pipeline)."""
    rng = np.random.default_rng(seed)
    dark = 255.0 * 0.35 * (frame.astype(np.float32) / 255.0) ** 2.2
    return np.clip(dark + rng.normal(0, 4, frame.shape), 0, 255).astype(np.uint8)


def real_sequences(image_root: Path, num_frames: int, backgrounds, objects, seeds, **scene):
    """(seed, day sequence) of each seed: the library's photographs and cut-outs under the scene
    generator's camera by day, with ``scene``'s SceneConfig fields on top."""
    from ..data.real_scenes import ImageLibrary, SceneConfig, SceneSequence
    library = ImageLibrary.from_patterns(image_root, backgrounds, objects)
    config = SceneConfig(num_frames=num_frames, light_levels=("day",), light_weights=(1.0,), **scene)
    for seed in seeds:
        scene_sequence = SceneSequence(library, config, seed)
        kind = "cutout" if scene_sequence.target_is_cutout else "region"
        yield seed, ClipSequence(f"real_{seed}_{kind}", [scene_sequence.frame(i) for i in range(num_frames)],
                                 scene_sequence.boxes)


def gone_sequences(image_root: Path, num_frames: int, backgrounds, objects, seeds):
    """Day sequences of each seed whose target is absent for a while and comes back elsewhere
    (dptracker_core.eval.gone_scenes), with GONE_SCENE's look-alikes."""
    from ..data.real_scenes import ImageLibrary, SceneConfig
    from .gone_scenes import GoneScene
    library = ImageLibrary.from_patterns(image_root, backgrounds, objects)
    config = SceneConfig(num_frames=num_frames, light_levels=("day",), light_weights=(1.0,), **GONE_SCENE)
    for seed in seeds:
        scene = GoneScene(library, config, seed)
        kind = "cutout" if scene.target_is_cutout else "region"
        yield ClipSequence(f"gone_{seed}_{kind}", [scene.frame(i) for i in range(num_frames)], scene.boxes)


def darkened(day: ClipSequence, seed: int) -> ClipSequence:
    """``day`` under the fixed night rule (``darken``), frame by frame."""
    return ClipSequence(f"{day.name}_night", [darken(f, seed * 1000 + i) for i, f in enumerate(day.frames)], day.boxes)


def training_sources(config: Path = TRAINING_CONFIG) -> tuple[list, list]:
    """The bundled model's training backgrounds and cut-outs (its real_scenes options)."""
    import yaml

    datasets = yaml.safe_load(config.read_text())["data"]["datasets"]
    options = next(d["options"] for d in datasets if d["name"] == "real_scenes")
    return options["backgrounds"], options["objects"]


def distractor_sequences(num_frames: int):
    from .distractor_scenes import DistractorScene, DistractorSceneConfig
    for seed in DISTRACTOR_SEEDS:
        scene = DistractorScene(DistractorSceneConfig(seed=seed, num_frames=num_frames))
        yield ClipSequence(f"distractor_{seed}", [scene.frame(i) for i in range(num_frames)], scene.boxes)


def night_flights(num_frames: int):
    from ..synthetic import NightSequenceConfig, generate_sequence
    for seed in FLIGHT_SEEDS:
        yield generate_sequence(NightSequenceConfig(width=640, height=480, num_frames=num_frames, seed=seed))


def write_sets(work: Path, image_root: Path, num_frames: int, validation: bool = False,
               requested=()) -> dict[str, Path]:
    """The held-out sets, or with ``validation`` the sets that settings and weights are chosen on:
    training sources under seeds that training never draws, by day and darkened (ValDay, ValNight),
    by day with deforming cut-outs (ValDeform), the training cut-outs over photographs held out by
    source, whose photo-region targets are unseen as well, by day and darkened (ValPhotoDay,
    ValPhotoNight), the night generator's flights over unseen cities (ValFlight) and, if ``requested``,
    targets that disappear on the training sources (ValGone). No Distractor set: its generator stays
    unseen. ON_REQUEST_SETS are written only if ``requested``; sets already under ``work`` are kept."""
    from ..synthetic import write_uavdark_layout

    expected = {name: n for name, n in (VALIDATION_SETS if validation else HELD_OUT_SETS).items()
                if name not in ON_REQUEST_SETS or name in requested}
    roots = {name: work / name for name in expected}
    missing = {name for name, n in expected.items() if len(list((roots[name] / "anno").glob("*.txt"))) != n}

    def write_day_and_night(day: str, night: str, sequences) -> None:
        if not {day, night} & missing:
            return
        for seed, day_sequence in sequences:
            write_uavdark_layout(roots[day], [day_sequence])
            write_uavdark_layout(roots[night], [darkened(day_sequence, seed)])

    def write(name: str, sequences) -> None:
        if name in missing:
            write_uavdark_layout(roots[name], sequences)

    if validation:
        backgrounds, objects = training_sources()
        write_day_and_night("ValDay", "ValNight", real_sequences(image_root, num_frames, backgrounds, objects, VALIDATION_SEEDS))
        write("ValDeform", (sequence for _, sequence in real_sequences(
            image_root, num_frames, backgrounds, objects, DEFORM_SEEDS, paste_probability=1.0,
            deform_amplitude=DEFORM_AMPLITUDE)))
        write_day_and_night("ValPhotoDay", "ValPhotoNight",
                            real_sequences(image_root, num_frames, VALIDATION_BACKGROUNDS, objects, PHOTO_SEEDS))
        write("ValFlight", night_flights(num_frames))
        write("ValGone", gone_sequences(image_root, num_frames, backgrounds, objects, VAL_GONE_SEEDS))
    else:
        write_day_and_night("RealDay", "RealNight",
                            real_sequences(image_root, num_frames, HELD_OUT_BACKGROUNDS, HELD_OUT_OBJECTS, REAL_SEEDS))
        write("Distractor", distractor_sequences(num_frames))
        write("Gone", gone_sequences(image_root, num_frames, HELD_OUT_BACKGROUNDS, HELD_OUT_OBJECTS, GONE_SEEDS))
    return roots


@dataclass(frozen=True)
class BaselineFactory:
    """A peer tracker by name, picklable for the runner's worker processes."""

    kind: str

    def __call__(self):
        from ..baselines import OpenCVTracker, StaticBox

        return StaticBox() if self.kind == "static" else OpenCVTracker(self.kind)


def result_name(name: str, settings: tuple) -> str:
    """A checkpoint's result folder (and tracker name in the tables): with tracker settings, their
    values are part of it, since the runner keeps a folder's complete results instead of rerunning."""
    return name + "".join(f"@{key}={value}" for key, value in settings)


def paired_difference(metrics: dict, reference: str, other: str) -> tuple[float, float]:
    """Mean per-sequence success difference ``other`` - ``reference`` and its standard error (the
    spread of the paired differences over the square root of their number): the yardstick for
    keeping a setting or weights."""
    names = sorted(metrics[reference]["per_sequence"])
    differences = np.array([metrics[other]["per_sequence"][n]["success"] - metrics[reference]["per_sequence"][n]["success"]
                            for n in names])
    spread = differences.std(ddof=1) / np.sqrt(len(differences)) if len(differences) > 1 else float("nan")
    return float(differences.mean()), float(spread)


def per_sequence_table(set_name: str, metrics: dict, confidence_aucs: dict | None = None) -> str:
    """Success per sequence and tracker; ``confidence_aucs``: {column: {tracker: ROC AUC}} rows."""
    trackers = list(metrics)
    names = sorted(next(iter(metrics.values()))["per_sequence"])
    lines = [f"| {set_name} sequence | " + " | ".join(trackers) + " |", "|---|" + "---:|" * len(trackers)]
    for name in names:
        row = [metrics[t]["per_sequence"].get(name, {}).get("success", float("nan")) for t in trackers]
        lines.append(f"| {name} | " + " | ".join(f"{v:.1f}" for v in row) + " |")
    lines.append("| **mean AUC / prec@20** | " + " | ".join(
        f"**{metrics[t]['success']:.1f}** / {metrics[t]['precision']:.1f}" for t in trackers) + " |")
    for column, aucs in (confidence_aucs or {}).items():   # trackers without scores (the baselines) have none
        lines.append(f"| **{column} ROC AUC** | " + " | ".join(
            f"{value:.3f}" if np.isfinite(value) else "–" for value in (aucs.get(t, np.nan) for t in trackers))
            + " |")
    if len(trackers) > 1:
        differences = (paired_difference(metrics, trackers[0], t) for t in trackers[1:])
        lines.append(f"| **minus {trackers[0]}, mean +- SE** | | " + " | ".join(
            f"{mean:+.1f} +- {spread:.1f}" for mean, spread in differences) + " |")
    return "\n".join(lines) + "\n"


def gate_record(paths, set_metrics: dict, deviations: dict, previous: dict | None = None) -> dict:
    """The accuracy gate of each reduced-precision path: success AUC within GATE_AUC_POINTS of torch
    fp32 on every held-out set; the mean box deviation from fp32 is reported beside it. Paths of
    ``previous`` (the gate file so far, maybe measured on another CPU) are kept unless measured again."""
    from ..tracker.paths import GATE_AUC_POINTS, cpu_flags

    record = {"reference": "torch:fp32", "auc_points": GATE_AUC_POINTS, "paths": dict((previous or {}).get("paths", {}))}
    for path in paths:
        per_set = {}
        for set_name, metrics in set_metrics.items():
            reference, reduced = metrics[gate_folder("torch:fp32")]["success"], metrics[gate_folder(path)]["success"]
            per_set[set_name] = {"auc_fp32": round(reference, 2), "auc": round(reduced, 2),
                                 "delta": round(reduced - reference, 2),
                                 "mean_box_deviation_px": round(deviations[path][set_name], 3)}
        passed = all(abs(v["delta"]) <= GATE_AUC_POINTS for v in per_set.values())
        record["paths"][path] = {"passed": passed, "cpu": cpu_description(cpu_flags()), "sets": per_set}
    return record


def gate_folder(path: str) -> str:
    return "gate_" + path.replace(":", "_")


def mean_box_deviation(results: Path, reference: Path, sequences) -> float:
    from .results import read_tracker_results

    ours, fp32 = read_tracker_results(results, sequences), read_tracker_results(reference, sequences)
    return float(np.mean([np.abs(ours[name] - fp32[name]).mean() for name in fp32]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", nargs="+", default=[str(bundled_checkpoint("t"))],
                        help="one or more DPTracker-T checkpoints (NAME=PATH names the result folder)")
    parser.add_argument("--image-root", type=Path, default=cache_root() / "image_sources",
                        help="tools/fetch_image_sources.sh's folder")
    parser.add_argument("--work", type=Path, default=Path("/tmp/dptracker_heldout"),
                        help="where the sets, results, reports and summary.md go (default %(default)s)")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--baselines", nargs="*", choices=("csrt", "kcf", "static"), default=("csrt", "kcf", "static"))
    parser.add_argument("--validation", action="store_true",
                        help="run the validation sets (training sources under unseen seeds, training cut-outs over "
                             "photographs held out by source, and night flights over unseen cities) instead of the held-out ones: "
                             "for choosing tracker settings and weights, never for reporting")
    parser.add_argument("--sets", nargs="+", metavar="SET",
                        help="run only these of the sets (e.g. ValPhotoDay ValPhotoNight); all of them are written, "
                             f"and {' and '.join(ON_REQUEST_SETS)} only when named here")
    parser.add_argument("--tracker", nargs="*", default=(), metavar="FIELD=VALUE",
                        help="flat tracker settings (dptracker_core.tracker.tracker_settings_from_flat) over the "
                             "checkpoint's stored ones, e.g. size_update_rate=0.5")
    parser.add_argument("--also", nargs="*", default=(), metavar="FIELD=VALUE",
                        help="also run each checkpoint with these flat settings on top of --tracker's, in the same run "
                             "(e.g. redetection=true beside the stored settings)")
    parser.add_argument("--size-study", action="store_true",
                        help="also measure how far each checkpoint's box size follows the search crop "
                             "(dptracker_core.eval.size_study; size_update_rate 1)")
    parser.add_argument("--gate", nargs="*", default=(), metavar="BACKEND:PRECISION",
                        help="also run the first checkpoint on these reduced-precision paths and on torch fp32, "
                             "and write <checkpoint>.gate.json (what backend auto reads)")
    args = parser.parse_args(argv)
    import yaml

    from ..tracker.paths import cpu_flags, has_native_bf16

    if any(path.endswith(":bf16") for path in args.gate) and not has_native_bf16(cpu_flags()):
        # OpenVINO would run fp32 here and the gate would record a pass that bf16 never earned.
        parser.error("a bf16 gate needs a CPU with native bf16 (avx512_bf16 or amx_bf16); this one has none")

    from .confidence import confidence_auc
    from .datasets import read_benchmark
    from .reacquisition import reacquisition_table
    from .report import markdown_table, write_report
    from .runner import CheckpointTrackerFactory, run_benchmark
    from .size_study import size_study_table, study_sizes

    settings = tuple((key, yaml.safe_load(value)) for key, value in (item.split("=", 1) for item in args.tracker))
    also = tuple((key, yaml.safe_load(value)) for key, value in (item.split("=", 1) for item in args.also))
    runs = [settings, (*settings, *also)] if also else [settings]
    sets = VALIDATION_SETS if args.validation else HELD_OUT_SETS
    if unknown := sorted(set(args.sets or ()) - set(sets)):
        parser.error(f"--sets: no set {', '.join(unknown)} in this run; it has {', '.join(sets)}")
    roots = write_sets(args.work, args.image_root, args.frames, args.validation, args.sets or ())
    if args.sets:
        roots = {name: root for name, root in roots.items() if name in args.sets}
    models = dict(item.split("=", 1) if "=" in item else (Path(item).stem, item) for item in args.checkpoint)
    summary, set_metrics, deviations = [], {}, {}
    for set_name, root in roots.items():
        sequences = read_benchmark("UAVDark135", root)
        results = args.work / "results" / set_name
        folders = []
        for name, checkpoint in models.items():
            for run in runs:
                folders.append(results / result_name(name, run))
                run_benchmark(sequences, CheckpointTrackerFactory(checkpoint, "t", tracker_settings=run), folders[-1],
                              args.workers, description=f"{set_name} {folders[-1].name}")
        if args.gate:
            gated_checkpoint = next(iter(models.values()))
            for path in ("torch:fp32", *args.gate):
                backend, precision = path.split(":")
                folders.append(results / gate_folder(path))
                run_benchmark(sequences, CheckpointTrackerFactory(gated_checkpoint, "t", backend, "cpu", precision,
                                                                      settings),
                              folders[-1], args.workers, description=f"{set_name} {path}")
            for path in args.gate:
                deviations.setdefault(path, {})[set_name] = mean_box_deviation(
                    results / gate_folder(path), results / gate_folder("torch:fp32"), sequences)
        if args.size_study:
            for name, checkpoint in models.items():
                study = CheckpointTrackerFactory(checkpoint, "t", tracker_settings=(*settings, ("size_update_rate", 1.0)))
                summary.append(size_study_table(f"{set_name} {name}", study_sizes(study(), sequences)))
                print(summary[-1])
        for kind in args.baselines:
            folders.append(results / {"csrt": "CSRT", "kcf": "KCF", "static": "StaticBox"}[kind])
            run_benchmark(sequences, BaselineFactory(kind), folders[-1], args.workers, description=f"{set_name} {kind}")
        metrics = write_report(set_name, sequences, folders, args.work / "report" / set_name)
        set_metrics[set_name] = metrics
        print(markdown_table([metrics]), end="")
        summary.append(per_sequence_table(set_name, metrics, {
            column: {folder.name: confidence_auc(sequences, folder, column) for folder in folders}
            for column in ("score", "confidence")}))
        if set_name in ON_REQUEST_SETS:
            summary.append(reacquisition_table(set_name, sequences, folders))
    if args.gate:
        from ..tracker.paths import gate_path

        target = gate_path(next(iter(models.values())))
        previous = json.loads(target.read_text()) if target.exists() else None
        record = gate_record(args.gate, set_metrics, deviations, previous)
        target.write_text(json.dumps(record, indent=1) + "\n")
        print(json.dumps(record, indent=1))
        print(f"accuracy gate written to {target}")
    (args.work / "summary.md").write_text("\n".join(summary))
    print("\n".join(summary))
    print(f"per-sequence success AUC: {args.work / 'summary.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
