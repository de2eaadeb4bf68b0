# Joint-space reference for the controller (ik -> controller).
#
# header.stamp: the time the reference is valid for. The ik stamps a reference on the trajectory
# generator's timed path ahead of the loop (its reference_lead): the controller interpolates between
# the references it holds.
std_msgs/Header header

# Reference joint angles [rad], index 0 = servo_a, 1 = servo_b.
float64[2] position
# Reference joint velocities [rad/s] (feed-forward).
float64[2] velocity
# Reference joint accelerations [rad/s^2] (feed-forward).
float64[2] acceleration
