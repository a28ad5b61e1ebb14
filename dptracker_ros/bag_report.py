"""dptracker-bag-report: CLE-over-frames plot and summary of a bag recorded by the tracker node.

The plot follows the real-world tests of the DPTracker paper (Fig. 6): the centre
location error per frame, with the frames whose CLE is within the threshold
(20 px) shaded. Writes ``cle.png``, ``summary.json`` and ``summary.txt`` to ``--out``,
and, when the bag holds ``~/target_direction``, ``bearing.png``: the target's azimuth
and elevation from the camera over time.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from .camera_geometry import bearing
from .conversions import stamp_to_ns
from .recorder import dptracker_typestore
from .topics import STATE_NAMES

TRACK_TOPIC = "/dptracker/track"
ERROR_TOPIC = "/dptracker/error"
DIRECTION_TOPIC = "/dptracker/target_direction"


@dataclass
class BagContents:
    stamps_ns: np.ndarray    # per Track message, in stamp order
    track_ids: np.ndarray
    states: np.ndarray
    scores: np.ndarray
    boxes: np.ndarray        # per Track message: x, y, width, height
    cle: np.ndarray          # per Track message; NaN where no TrackError has its stamp
    iou: np.ndarray


def read_bag(path: Path, track_topic: str = TRACK_TOPIC, error_topic: str = ERROR_TOPIC) -> BagContents:
    typestore = dptracker_typestore()
    tracks, errors = [], {}
    with Reader(path) as reader:   # (below: rosbags reads every connection when given none)
        connections = [c for c in reader.connections if c.topic in (track_topic, error_topic)]
        for connection, _, raw in reader.messages(connections=connections) if connections else ():
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            stamp = stamp_to_ns(msg.header.stamp)
            if connection.topic == track_topic:
                tracks.append((stamp, msg.track_id, msg.state, msg.score, (msg.x, msg.y, msg.width, msg.height)))
            else:
                errors[stamp] = (msg.cle, msg.iou)
    tracks.sort()
    stamps = np.array([t[0] for t in tracks], dtype=np.int64)
    matched = [errors.get(int(s), (math.nan, math.nan)) for s in stamps]
    return BagContents(stamps, np.array([t[1] for t in tracks], dtype=np.int64),
                       np.array([t[2] for t in tracks], dtype=np.int64),
                       np.array([t[3] for t in tracks], dtype=np.float64),
                       np.array([t[4] for t in tracks], dtype=np.float64).reshape(-1, 4),
                       np.array([m[0] for m in matched], dtype=np.float64).reshape(-1),
                       np.array([m[1] for m in matched], dtype=np.float64).reshape(-1))


def read_bearings(path: Path, topic: str = DIRECTION_TOPIC) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns) and (azimuth, elevation) in degrees of the target directions in the bag, in stamp order."""
    typestore = dptracker_typestore()
    rows = []
    with Reader(path) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=connections) if connections else ():
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            vector = msg.vector
            rows.append((stamp_to_ns(msg.header.stamp), *np.degrees(bearing(vector.x, vector.y, vector.z))))
    rows.sort()
    return (np.array([r[0] for r in rows], dtype=np.int64),
            np.array([r[1:] for r in rows], dtype=np.float64).reshape(-1, 2))


def summarize(contents: BagContents, cle_threshold: float) -> dict:
    tracking = contents.track_ids != 0
    measured = ~np.isnan(contents.cle)
    cle = contents.cle[measured]
    duration_s = (contents.stamps_ns[-1] - contents.stamps_ns[0]) * 1e-9 if len(contents.stamps_ns) > 1 else 0.0

    def finite_or_none(value: float):
        return None if math.isnan(value) else value

    return {
        "frames": len(contents.stamps_ns),
        "frames_tracked": int(tracking.sum()),
        "tracks": sorted(int(t) for t in set(contents.track_ids[tracking].tolist())),
        "frames_by_state": {name: int((contents.states == value).sum()) for value, name in STATE_NAMES.items()},
        "frames_with_ground_truth": int(measured.sum()),
        "cle_threshold_px": cle_threshold,
        "cle_mean_px": finite_or_none(float(cle.mean())) if len(cle) else None,
        "cle_median_px": finite_or_none(float(np.median(cle))) if len(cle) else None,
        "success_rate": float((cle <= cle_threshold).mean()) if len(cle) else None,
        "iou_mean": float(np.nanmean(contents.iou[measured])) if len(cle) else None,
        "score_mean": float(contents.scores[tracking].mean()) if tracking.any() else None,
        "duration_s": duration_s,
        "fps_from_stamps": (len(contents.stamps_ns) - 1) / duration_s if duration_s > 0 else None,
    }


def summary_text(bag: Path, summary: dict) -> str:
    def fmt(value, spec):
        return "n/a" if value is None else format(value, spec)

    states = ", ".join(f"{name} {count}" for name, count in summary["frames_by_state"].items())
    return "\n".join([
        f"bag: {bag}",
        f"frames: {summary['frames']} ({states}); tracks: {summary['tracks'] or 'none'}",
        f"frames with ground truth: {summary['frames_with_ground_truth']}",
        f"CLE mean: {fmt(summary['cle_mean_px'], '.2f')} px, median: {fmt(summary['cle_median_px'], '.2f')} px",
        f"success rate (CLE <= {summary['cle_threshold_px']:g} px): {fmt(summary['success_rate'], '.1%')}",
        f"IoU mean: {fmt(summary['iou_mean'], '.3f')}; score mean: {fmt(summary['score_mean'], '.3f')}",
        f"duration: {summary['duration_s']:.2f} s; fps from stamps: {fmt(summary['fps_from_stamps'], '.2f')}",
        f"frames with a target direction: {summary['frames_with_direction']}"
        + (" (bearing.png)" if summary["frames_with_direction"] else ""),
    ]) + "\n"


def _runs(mask: np.ndarray):
    """(start, stop) index pairs of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)


def plot_cle(contents: BagContents, summary: dict, title: str, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    threshold = summary["cle_threshold_px"]
    frames = np.arange(len(contents.cle))
    figure, axis = plt.subplots(figsize=(10, 4), dpi=120)
    for index, (start, stop) in enumerate(_runs(contents.cle <= threshold)):
        axis.axvspan(start - 0.5, stop - 0.5, color="tab:green", alpha=0.18, linewidth=0,
                     label=f"CLE <= {threshold:g} px" if index == 0 else None)
    axis.plot(frames, contents.cle, color="tab:red", linewidth=1.4, label="CLE")
    axis.axhline(threshold, color="black", linestyle="--", linewidth=1, label=f"threshold {threshold:g} px")
    for index, start in enumerate(np.flatnonzero(np.diff(contents.track_ids) != 0) + 1):
        if contents.track_ids[start]:
            axis.axvline(start - 0.5, color="tab:blue", linestyle=":", linewidth=1,
                         label="(re)initialized" if index == 0 else None)
    axis.set_xlabel("frame")
    axis.set_ylabel("center location error (px)")
    axis.set_xlim(-0.5, max(len(frames) - 0.5, 0.5))
    axis.set_ylim(bottom=0)
    mean, rate = summary["cle_mean_px"], summary["success_rate"]
    subtitle = ("no ground truth in the bag" if mean is None else
                f"CLE mean {mean:.1f} px, success rate {rate:.1%} of {summary['frames_with_ground_truth']} frames")
    axis.set_title(f"{title}\n{subtitle}", fontsize=10)
    _finish(figure, axis, path)


def plot_bearing(stamps_ns: np.ndarray, bearings_deg: np.ndarray, start_ns: int, title: str, path: Path) -> None:
    """Azimuth and elevation of the target over time (s from ``start_ns``), one point per tracked frame."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seconds = (stamps_ns - start_ns) * 1e-9
    if len(seconds) > 2:   # no line across the frames without a direction (LOST, IDLE, dropped)
        gaps = np.flatnonzero(np.diff(seconds) > 3 * np.median(np.diff(seconds))) + 1
        seconds = np.insert(seconds, gaps, np.nan)
        bearings_deg = np.insert(bearings_deg, gaps, np.nan, axis=0)
    figure, axis = plt.subplots(figsize=(10, 4), dpi=120)
    axis.plot(seconds, bearings_deg[:, 0], ".-", color="tab:blue", markersize=3, linewidth=1, label="azimuth (right +)")
    axis.plot(seconds, bearings_deg[:, 1], ".-", color="tab:purple", markersize=3, linewidth=1,
              label="elevation (up +)")
    axis.axhline(0, color="black", linewidth=0.8)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("bearing from the optical axis (deg)")
    axis.set_title(f"{title}\n{len(stamps_ns)} frames with a target direction (TRACKING)", fontsize=10)
    _finish(figure, axis, path)


def _finish(figure, axis, path: Path) -> None:
    """The report's figures share their grid, legend and layout; written, then closed."""
    import matplotlib.pyplot as plt

    axis.grid(alpha=0.3)
    axis.legend(loc="upper right", fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dptracker-bag-report", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", type=Path, help="rosbag2 folder recorded by dptracker-node (bag_path)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--cle-threshold", type=float, default=20.0, help="success threshold, px (default 20)")
    parser.add_argument("--track-topic", default=TRACK_TOPIC)
    parser.add_argument("--error-topic", default=ERROR_TOPIC)
    parser.add_argument("--direction-topic", default=DIRECTION_TOPIC)
    args = parser.parse_args(argv)
    try:
        contents = read_bag(args.bag, args.track_topic, args.error_topic)
        bearing_stamps, bearings = read_bearings(args.bag, args.direction_topic)
    except (ReaderError, OSError) as error:
        print(f"dptracker-bag-report: error: {args.bag}: {error}", file=sys.stderr)
        return 1
    if not len(contents.stamps_ns):
        print(f"dptracker-bag-report: error: {args.bag}: no {args.track_topic} messages", file=sys.stderr)
        return 1
    summary = summarize(contents, args.cle_threshold)
    summary["frames_with_direction"] = len(bearing_stamps)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    text = summary_text(args.bag, summary)
    (args.out / "summary.txt").write_text(text)
    plot_cle(contents, summary, f"{args.bag.name}: center location error per frame", args.out / "cle.png")
    if len(bearing_stamps):
        plot_bearing(bearing_stamps, bearings, int(contents.stamps_ns[0]), f"{args.bag.name}: bearing of the target",
                     args.out / "bearing.png")
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
