# Steady-state Kalman observer (report 6.3), plugin "kalman", parameters under kalman.
kalman:
  q:
    type: double
    default_value: 50.0
    description: "process noise intensity, Q = q I2 (report 6.3)"
    validation:
      bounds<>: [1.0e-09, 1.0e+09]
  r:
    type: double
    default_value: 0.1
    description: "measurement noise R (report 6.3)"
    validation:
      bounds<>: [1.0e-12, 1.0e+09]
