# Filtered-derivative observer (report 5.2, 5.4.2), plugin "derivative", parameters under derivative.
derivative:
  cutoff:
    type: double
    default_value: 50.0
    description: "cutoff [rad/s] (report 5.4.2)"
    validation:
      bounds<>: [1.0, 5000.0]
  damping:
    type: double
    default_value: 0.9
    description: "damping (report 5.2)"
    validation:
      bounds<>: [0.1, 2.0]
