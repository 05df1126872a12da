# One landmark: a stable identifier and a position.
#
# The frame of `position` is the header.frame_id of the enclosing
# lislam_msgs/LandmarkArray: the body (IMU) frame for a measurement y_i,
# a world frame for a map entry p_i.

# Landmark identifier, stable over the whole log.
int64 id

# Position [m].
geometry_msgs/Point position
