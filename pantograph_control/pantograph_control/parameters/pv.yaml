# PV controller (report 5.2), plugin "pv", parameters under pv.
pv:
  design:
    type: string
    default_value: specification
    description: "specification: Kp, Kv from peak_time and overshoot; gains: kp and kv as given"
    validation:
      one_of<>: [[specification, gains]]
  peak_time:
    type: double
    default_value: 0.3
    description: "design peak time [s] (report 5.2)"
    validation:
      bounds<>: [0.01, 10.0]
  overshoot:
    type: double
    default_value: 0.2
    description: "design overshoot [%] (report 5.2)"
    validation:
      bounds<>: [0.001, 90.0]
  kp:
    type: double
    default_value: 15.5
    description: "position gain [V/rad] with design: gains (report 5.2 prints 15.5)"
    validation:
      gt<>: [0.0]
      lt_eq<>: [1000.0]
  kv:
    type: double
    default_value: 0.535
    description: "velocity gain [V s/rad] with design: gains (report 5.2 prints 0.535)"
    validation:
      gt<>: [0.0]
      lt_eq<>: [100.0]
