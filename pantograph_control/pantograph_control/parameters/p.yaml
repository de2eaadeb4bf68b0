# P controller (report 5.1), plugin "p", parameters under p.
p:
  kp:
    type: double
    default_value: 10.0
    description: "P gain [V/rad] (report 5.1)"
    validation:
      gt<>: [0.0]
      lt_eq<>: [1000.0]
