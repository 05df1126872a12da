# The innovation of one landmark frame, before the observer's correction.
#
# r_i = R_hat (y_i - y_hat_i) = R_hat y_i - (p_hat_i - x_hat) for each landmark i of
# the frame (docs/observer.md), expressed in the world frame. It is available
# without ground truth. A landmark seen for the first time with
# landmark_init: measurement has r_i = 0; it is also listed in new_landmark_ids.

# stamp: time of the landmark frame; frame_id: the world (map) frame.
std_msgs/Header header

# innovations[j] is r_i of landmark landmark_ids[j] [m]. Same length.
int64[] landmark_ids
geometry_msgs/Vector3[] innovations

# Landmarks initialised by this frame.
int64[] new_landmark_ids

# Landmarks whose innovation was rejected (gated out) and not used in the correction.
int64[] rejected_landmark_ids

# Omega_Delta of eq. (18), the attitude correction rate [rad/s].
geometry_msgs/Vector3 omega_delta

# Duration h the correction was applied for (time since the previous one, capped) [s].
float64 correction_duration
