# State feedback with integral action by LQ, Q = I3 (report 6.1.2, 6.2.2, 6.3.2), plugin
# "state_feedback_lq", parameters under lq: the input weight R per observer.
lq:
  derivative:
    r:
      type: double
      default_value: 10.0
      description: "input weight R with the derivative observer (report 6.1.2)"
      validation:
        bounds<>: [1.0e-06, 1.0e+06]
  luenberger:
    r:
      type: double
      default_value: 1.0
      description: "input weight R with the Luenberger observer (report 6.2.2)"
      validation:
        bounds<>: [1.0e-06, 1.0e+06]
  kalman:
    r:
      type: double
      default_value: 5.0
      description: "input weight R with the Kalman observer (report 6.3.2)"
      validation:
        bounds<>: [1.0e-06, 1.0e+06]
