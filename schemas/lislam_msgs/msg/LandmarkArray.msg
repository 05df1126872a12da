# A set of landmarks at one instant.
#
# Either a landmark frame (the measurements y_i = R^T (p_i - x) of the landmarks
# seen at header.stamp, expressed in the body frame header.frame_id), or a map
# (the positions p_i, true or estimated, in the world frame header.frame_id).
# Ids are unique within one message.

# stamp: time of the measurement (or of the estimate); frame_id: frame of the positions.
std_msgs/Header header

lislam_msgs/Landmark[] landmarks
