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
  band_gain:
    type: bool
    default_value: true
    description: "a second gain where the estimated speed is below band_velocity: Q and R on the model linearised on the friction's Stribeck branch (false = the report's single gain)"
  band_velocity:
    type: double
    default_value: 0.15
    description: "speed [rad/s] below which the band gain applies (1.5 x the Stribeck velocity 0.1 rad/s)"
    validation:
      bounds<>: [1.0e-06, 100.0]
