# Tracker output for one camera frame.

# Stamp and frame_id copied from the image the box was estimated on.
std_msgs/Header header

# Tracking states.
uint8 STATE_IDLE=0      # no target initialised
uint8 STATE_TRACKING=1  # target tracked in this frame
uint8 STATE_LOST=2      # target initialised but not found in this frame

# Id of the target, assigned by InitTrack (0 = none).
uint32 track_id
# One of the STATE_* constants above.
uint8 state

# Bounding box in image pixels: top-left corner and size.
float32 x       # left edge, px
float32 y       # top edge, px
float32 width   # px
float32 height  # px

# The network's peak score for this box, 0..1 (the official tracker's).
float32 score
# How likely the box is on the target, 0..1: the confidence TRACKING and LOST follow (the checkpoint's
# on-target model, or the peak score where it has none).
float32 confidence
# True while LOST with re-detection searching the whole frame for the target.
bool searching
