"""Every parameter of the tracker node, in one table: name, default, descriptor.

The defaults here equal config/dptracker.yaml (a test checks it). Parameters
marked read-only configure things built once at start (the network, the
subscriptions, the bag); the others may be set at runtime (``ros2 param set``).
"""
from __future__ import annotations

from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from dptracker_core.tracker.registry import BACKENDS

from .conversions import DEFAULT_MAX_PIXELS

VARIANTS = ("t", "b")
PRECISIONS = ("auto", "fp32", "fp16", "bf16")
IMAGE_QOS = ("sensor_data", "reliable")


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: object
    description: str
    read_only: bool = True
    choices: tuple[str, ...] = ()
    value_range: tuple[float, float] | None = None
    dynamic_typing: bool = False     # e.g. 'auto' or a number

    def descriptor(self) -> ParameterDescriptor:
        description = self.description
        if self.choices:
            description += f" (one of: {', '.join(self.choices)})"
        descriptor = ParameterDescriptor(name=self.name, description=description, read_only=self.read_only,
                                         dynamic_typing=self.dynamic_typing)
        if self.value_range is not None:
            low, high = self.value_range
            if isinstance(self.default, int) and not isinstance(self.default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
        return descriptor


STORED = -1.0   # a threshold parameter's value that stands for the checkpoint's

PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("autostart", True, "configure and activate at start (lifecycle); false: wait in unconfigured "
                  "for ~/change_state"),
    ParameterSpec("checkpoint", "", "DPTracker weights (.pth); empty: the bundled model "
                  "dptracker_core/assets/dptracker_<variant>_bundled.pth"),
    ParameterSpec("variant", "t", "network variant: t = ViT-Tiny, b = ViT-Base", choices=VARIANTS),
    ParameterSpec("backend", "auto", "inference backend; auto: the fastest that passed the accuracy gate on "
                  "this CPU (dptracker_core.tracker.paths)", choices=("auto", *BACKENDS)),
    ParameterSpec("device", "cpu", "inference device: cpu, cuda, cuda:N (torch) or an OpenVINO device name"),
    ParameterSpec("precision", "auto", "inference precision; auto: chosen with the backend", choices=PRECISIONS),
    ParameterSpec("num_threads", "auto", "inference threads: a positive integer, or auto = every usable CPU "
                  "up to 2, one left to ROS beyond (torch: one left whenever there are 2 or more)",
                  dynamic_typing=True),
    ParameterSpec("score_threshold", STORED, "state becomes LOST after lost_frames consecutive frames whose "
                  "confidence is below this (the checkpoint's on-target confidence, else the peak score); "
                  "-1: the checkpoint's threshold (0.25 where it stores none)", read_only=False, value_range=(STORED, 1.0)),
    ParameterSpec("found_score_threshold", STORED, "state becomes TRACKING again at the first frame whose "
                  "confidence is at least this (a re-detection candidate must reach it too); -1: the "
                  "checkpoint's threshold (0.4 where it stores none)", read_only=False, value_range=(STORED, 1.0)),
    ParameterSpec("redetection", "stored", "while LOST, search the whole frame for the target and take it back "
                  "once the network confirms it (dptracker_core.tracker.redetection): true, false, or stored = as "
                  "the checkpoint's settings say (on for the bundled model, off for the official checkpoints)",
                  dynamic_typing=True),
    ParameterSpec("lost_frames", 3, "consecutive low-confidence frames before LOST", read_only=False,
                  value_range=(1, 10000)),
    ParameterSpec("cle_threshold", 20.0, "a frame is a success when its centre location error is at most "
                  "this many pixels (20 px, as in the paper)", read_only=False, value_range=(0.0, 10000.0)),
    ParameterSpec("publish_debug_image", False, "publish ~/debug_image: the frame with the box and state drawn",
                  read_only=False),
    ParameterSpec("image_qos", "sensor_data", "QoS of the image subscriptions: sensor_data = best effort "
                  "(REP-2003), reliable = for reliable-only publishers and bag playback", choices=IMAGE_QOS),
    ParameterSpec("subscribe_compressed", False, "also subscribe image/compressed (sensor_msgs/CompressedImage, "
                  "decoded with OpenCV)"),
    ParameterSpec("frame_buffer_size", 30, "recent frames kept so that ~/initialize can use the frame the box "
                  "was drawn on (matched by stamp)", value_range=(1, 1000)),
    ParameterSpec("frame_buffer_megabytes", 256, "the recent frames kept use at most this many MiB (the newest "
                  "always stays)", value_range=(1, 65536)),
    # Below Pillow's decompression-bomb limit (89.5 Mpx), which the compressed header check relies on.
    ParameterSpec("max_image_pixels", DEFAULT_MAX_PIXELS, "larger images (width x height, raw or from a compressed "
                  "header) are refused before decoding", value_range=(1, 80_000_000)),
    ParameterSpec("bag_path", "", "record tracks and errors to this rosbag2 folder (MCAP, must not exist); "
                  "empty: no recording"),
    ParameterSpec("record_images", False, "also record the input images into the bag"),
)

PARAMETER_DEFAULTS = {spec.name: spec.default for spec in PARAMETERS}
