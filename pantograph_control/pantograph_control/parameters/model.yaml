# The servo model the controller and observer nodes design for (report 4.3), per joint
# [servo_a, servo_b].
model:
  model:
    gain:
      type: double_array
      default_value: [1.53, 1.53]
      description: "K per joint [rad/(V s)] (report 4.3)"
      validation:
        fixed_size<>: [2]
        element_bounds<>: [0.01, 100.0]
    time_constant:
      type: double_array
      default_value: [0.0439, 0.0439]
      description: "tau per joint [s] (report 4.3)"
      validation:
        fixed_size<>: [2]
        element_bounds<>: [0.0001, 10.0]
    delay:
      type: double_array
      default_value: [0.01, 0.01]
      description: "input delay d per joint [s] (report 4.3)"
      validation:
        fixed_size<>: [2]
        element_bounds<>: [0.0, 1.0]
