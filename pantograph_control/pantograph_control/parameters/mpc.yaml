# Model predictive control (report 7.2), plugin "mpc", parameters under mpc.
mpc:
  period:
    type: double
    default_value: 0.005
    description: "solve period [s], rounded to whole ticks of the loop (5 ms: 200 Hz at 1 kHz, 250 Hz at 500 Hz)"
    validation:
      bounds<>: [0.0005, 1.0]
  horizon:
    type: int
    default_value: 20
    description: "horizon N [samples]"
    validation:
      bounds<>: [2, 200]
  solver:
    type: string
    default_value: daqp
    description: "CasADi conic plugin"
    validation:
      one_of<>: [[daqp, qpoases, osqp, proxqp, highs, qrqp]]
  tracking_weight:
    type: double
    default_value: 60000.0
    description: "weight on the joint-angle error [V^2/rad^2]"
    validation:
      bounds<>: [1.0e-06, 1.0e+09]
  velocity_weight:
    type: double
    default_value: 30.0
    description: "weight on the joint-velocity error [V^2 s^2/rad^2]; 30 (the design's 6 gives the faster step on an exact model) holds a plant 30 % faster or with a 3 ms delay"
    validation:
      bounds<>: [0.0, 1.0e+09]
  input_rate_weight:
    type: double
    default_value: 0.5
    description: "weight on input changes (the design's 1; 0.5 beside velocity_weight 30)"
    validation:
      bounds<>: [0.0, 1.0e+06]
  soft_bounds:
    type: bool
    default_value: false
    description: "soft joint bounds output_min..output_max on (report 7.2.3)"
  output_min:
    type: double_array
    default_value: [-0.1, -0.5]
    description: "soft lower joint bounds [rad] with soft_bounds (report 7.2.3)"
    validation:
      fixed_size<>: [2]
  output_max:
    type: double_array
    default_value: [0.5, 0.1]
    description: "soft upper joint bounds [rad] with soft_bounds (report 7.2.3)"
    validation:
      fixed_size<>: [2]
  dead_zone_compensation:
    type: double
    default_value: 0.0
    description: "break-away voltage added at rest [V]; 0 = off"
    validation:
      bounds<>: [0.0, 2.0]
  friction_static:
    type: double
    default_value: 0.25
    description: "friction compensation at rest [V] (the simulator's dead zone, report 4.2.5; 0 = off)"
    validation:
      bounds<>: [0.0, 2.0]
  friction_coulomb:
    type: double
    default_value: 0.0
    description: "friction compensation above the Stribeck velocity [V]"
    validation:
      bounds<>: [0.0, 2.0]
  friction_stribeck_velocity:
    type: double
    default_value: 0.1
    description: "velocity where the friction reaches its Coulomb level [rad/s]"
    validation:
      bounds<>: [0.001, 10.0]
  friction_smoothing:
    type: double
    default_value: 0.02
    description: "velocity band smoothing the friction's sign [rad/s]"
    validation:
      bounds<>: [0.0001, 1.0]
  encoder_resolution:
    type: double
    default_value: 0.0015339807878856412
    description: "one encoder count [rad] (2 pi / 4096, the SRV02's): the MPC's estimator takes a reading as the angle within +/- half a count; 0 = as the angle itself"
    validation:
      bounds<>: [0.0, 0.1]
  time_budget:
    type: double
    default_value: 0.0
    description: "wall time a solve may take before the LQ law answers the tick [s]; 0 = the MPC period (a lockstep run may set it large)"
    validation:
      bounds<>: [0.0, 10.0]
