# Errors of the estimate against ground truth at one instant.
#
# R, v, x, p_i are the true attitude, velocity, position and landmarks; R_hat,
# v_hat, x_hat, p_hat_i the estimates. R_E = R R_hat^T is the attitude error.

# stamp: time of the estimate; frame_id: the world frame.
std_msgs/Header header

# Reduced attitude error (error of the estimated gravity direction) [rad].
float64 reduced_attitude_error

# Velocity error expressed in the body frame [m/s].
float64 body_velocity_error

# Relative landmark errors: landmark_errors[j] is the error of landmark
# landmark_ids[j] [m]. Both arrays have the same length.
int64[] landmark_ids
float64[] landmark_errors

# Largest entry of landmark_errors (0 when there is none) [m].
float64 max_landmark_error

# Value of the observer's Lyapunov function [dimensionless].
float64 lyapunov

# Roll, pitch and yaw of R_E, with R_E = Rz(yaw) Ry(pitch) Rx(roll) [rad].
float64 roll_error
float64 pitch_error
float64 yaw_error

# Position error x - R_E x_hat, in the world frame [m].
geometry_msgs/Vector3 position_error
