"""Running a tracker over a benchmark (one-pass evaluation).

Each sequence is tracked from its first ground-truth box to its last frame; the
first line of ``<seq>.txt`` is that initialisation box, as in pysot and
pytracking.  Sequences run in parallel in spawned worker processes; each worker
builds its tracker once and limits torch to one thread so that N workers use
N cores instead of oversubscribing them.  Result files are written atomically
and complete ones are skipped, so an interrupted run resumes where it stopped.
"""

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..box_files import write_boxes
from ..environment import spawned_child_ended
from ..images import read_rgb
from ..tracker.confidence import FEATURE_NAMES
from .results import frames_path, is_complete, result_path, time_path

# The columns of ``<seq>_frames.txt``: the peak score, the confidence the state follows, the state
# (TrackState's values), whether re-detection was searching, and the confidence's evidence.
FRAME_COLUMNS = ("score", "confidence", "state", "searching", *FEATURE_NAMES)


@dataclass(frozen=True)
class CheckpointTrackerFactory:
    """Builds the DPTracker tracker; a picklable value so spawned workers can call it."""

    checkpoint: str
    variant: str
    backend: str = "auto"
    device: str = "cpu"
    precision: str = "auto"
    tracker_settings: tuple[tuple[str, object], ...] = ()   # flat tracker settings over the stored ones

    def __call__(self):
        from dptracker_core.tracker import Tracker, stored_tracker_settings

        # Without overrides from_checkpoint applies the stored settings itself: no second read of the file.
        settings = stored_tracker_settings(self.checkpoint, **dict(self.tracker_settings)) if self.tracker_settings else None
        return Tracker.from_checkpoint(self.checkpoint, variant=self.variant, backend=self.backend,
                                       device=self.device, precision=self.precision, settings=settings)


def _frame_record(result) -> list[float]:
    """One ``FRAME_COLUMNS`` row of a result: NaN where a tracker's results have no such field."""
    features = tuple(getattr(result, "features", ()))
    state = getattr(result, "state", None)
    return [float(getattr(result, "score", np.nan)), float(getattr(result, "confidence", np.nan)),
            np.nan if state is None else float(state), float(getattr(result, "searching", np.nan)),
            *(features if len(features) == len(FEATURE_NAMES) else [np.nan] * len(FEATURE_NAMES))]


def track_sequence(tracker, sequence):
    """Boxes ``(N, 4)``, per-frame tracker seconds ``(N,)`` (image loading excluded) and per-frame records
    ``(N, len(FRAME_COLUMNS))``: peak score, confidence, state, searching and the confidence's evidence, NaN
    for the initialisation frame and where a tracker's results have none (the baselines)."""
    boxes, seconds, records = [], [], []
    for index, frame_path in enumerate(sequence.frame_paths):
        image = read_rgb(frame_path)
        start = time.perf_counter()
        if index == 0:
            box, record = tuple(float(v) for v in sequence.ground_truth[0]), [np.nan] * len(FRAME_COLUMNS)
            tracker.initialize(image, box)
        else:
            result = tracker.track(image)
            box, record = result.box, _frame_record(result)
        seconds.append(time.perf_counter() - start)
        boxes.append(box)
        records.append(record)
    return np.asarray(boxes, dtype=np.float64), np.asarray(seconds), np.asarray(records, dtype=np.float64)


def _write_atomically(path, write):
    partial = path.with_name(path.name + ".partial")
    write(partial)
    os.replace(partial, path)


def save_sequence_result(results_dir, sequence_name, boxes, seconds, records):
    # The box file goes last: its presence with a full line count marks the sequence as done.
    _write_atomically(time_path(results_dir, sequence_name),
                      lambda path: np.savetxt(path, seconds, fmt="%.6f"))
    if not np.isnan(records[:, 0]).all():
        _write_atomically(frames_path(results_dir, sequence_name),
                          lambda path: np.savetxt(path, records, fmt="%.6g", header=" ".join(FRAME_COLUMNS)))
    _write_atomically(result_path(results_dir, sequence_name), lambda path: write_boxes(path, boxes))


_worker_tracker = None


def _start_worker(tracker_factory):
    from ..tracker import set_torch_threads

    set_torch_threads(1)   # one thread per worker process: the workers are the parallelism
    global _worker_tracker
    _worker_tracker = tracker_factory()


def _run_job(job):
    sequence, results_dir = job
    save_sequence_result(results_dir, sequence.name, *track_sequence(_worker_tracker, sequence))
    return sequence.name


def run_benchmark(sequences, tracker_factory, results_dir, workers=1, description="tracking"):
    """Track every sequence without a complete result; returns the names that were run."""
    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    pending = [sequence for sequence in sequences if not is_complete(results_dir, sequence)]
    if not pending:
        return []
    context = multiprocessing.get_context("spawn")
    jobs = [(sequence, results_dir) for sequence in pending]
    # A process pool that fails loudly: a worker whose tracker cannot be built
    # breaks the pool (BrokenProcessPool) instead of being respawned forever.
    try:
        with ProcessPoolExecutor(min(workers, len(pending)), mp_context=context, initializer=_start_worker,
                                 initargs=(tracker_factory,)) as pool:
            futures = [pool.submit(_run_job, job) for job in jobs]
            done = [future.result() for future in
                    tqdm(as_completed(futures), total=len(futures), desc=description, unit="seq")]
    except BrokenProcessPool as error:
        raise spawned_child_ended("an evaluation worker", None) from error
    return sorted(done)
