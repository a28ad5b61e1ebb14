# Parameters of the DPTracker node (node name: dptracker); defaults of dptracker_ros/parameters.py.
# Use: dptracker-node --ros-args --params-file config/dptracker.yaml -r image:=/camera/image_raw
dptracker:
  ros__parameters:
    autostart: true                 # configure + activate at start; false: wait for ~/change_state
    checkpoint: ""                  # empty: bundled dptracker_core/assets/dptracker_<variant>_bundled.pth
    variant: "t"                    # t (ViT-Tiny) or b (ViT-Base)
    backend: "auto"                 # auto (fastest gated path for this CPU), torch, onnxruntime or openvino
    device: "cpu"
    precision: "auto"               # auto, fp32, fp16 or bf16
    num_threads: "auto"             # inference threads: auto (CPUs up to 2, one left to ROS beyond) or a count
    score_threshold: -1.0           # LOST after lost_frames frames with a confidence below this; -1: the checkpoint's
    found_score_threshold: -1.0     # TRACKING again at a frame with a confidence of at least this; -1: the checkpoint's
    lost_frames: 3
    redetection: "stored"           # search the whole frame while LOST: true, false or stored (the checkpoint's: on for the bundled model)
    cle_threshold: 20.0             # px; success rate = share of frames with CLE <= this
    publish_debug_image: false      # ~/debug_image with the box drawn
    image_qos: "sensor_data"        # sensor_data (best effort) or reliable
    subscribe_compressed: false     # also subscribe image/compressed
    frame_buffer_size: 30           # frames kept for ~/initialize by stamp
    frame_buffer_megabytes: 256     # ... and at most this many MiB of them
    max_image_pixels: 16777216      # larger images are refused before decoding (4096 x 4096)
    bag_path: ""                    # record to this rosbag2 folder (MCAP); empty: off
    record_images: false            # also record the input images
