# Estimated joint state (observer -> controller).
#
# header.stamp: the stamp of the joint_states message the estimate was computed from (tick k).
std_msgs/Header header

# Observer names (the value of `observer` below and of the observer's `observer` parameter).
string OBSERVER_DERIVATIVE = "derivative"   # filtered derivative of the encoder angle (report 5.2, 6.1)
string OBSERVER_LUENBERGER = "luenberger"   # Luenberger observer (report 6.2)
string OBSERVER_KALMAN = "kalman"           # steady-state Kalman filter (report 6.3)

# Estimated joint angles [rad], index 0 = servo_a, 1 = servo_b.
float64[2] position
# Estimated joint angular velocities [rad/s].
float64[2] velocity
# Innovation: measured angle minus the observer's prediction [rad] (0 for the derivative filter).
float64[2] innovation
# Name of the observer that produced the estimate (one of the OBSERVER_* constants).
string observer

# What the driver reported with the same stamp (joint_states), passed on so the controller needs no
# subscription of its own: the encoder angle [rad] and the voltage applied from this stamp on [V]
# (effort). Exactly 0 V on both joints while the controller commanded otherwise means the driver is
# not applying its commands (disabled, e-stopped, watchdog): the controller restarts bumplessly
# from 0 V instead of winding up. Valid only when has_measurement is true (our observer node always
# fills them; another observer may leave them empty).
bool has_measurement
float64[2] measured_position
float64[2] applied_voltage
