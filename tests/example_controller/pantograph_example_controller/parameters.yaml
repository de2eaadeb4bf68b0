# The example controller's parameters (generate_parameter_library format), declared by the
# controller node under the plugin's prefix: example_p.kp, example_p.voltage_offset.
example_p:
  kp:
    type: double
    default_value: 5.0
    description: "proportional gain [V/rad]"
    validation:
      bounds<>: [0.0, 100.0]
  voltage_offset:
    type: double
    default_value: 0.0
    description: "constant voltage added on both joints [V] (to see the law in the commands)"
    validation:
      bounds<>: [-1.0, 1.0]
