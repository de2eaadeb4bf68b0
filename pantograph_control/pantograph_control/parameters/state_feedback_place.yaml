# State feedback with integral action by pole placement (report 6.1.1, 6.2.1, 6.3.1), plugin
# "state_feedback_place", parameters under place: the closed-loop poles per observer.
place:
  derivative:
    poles:
      type: double_array
      default_value: [-13.0, -15.0, -17.0]
      description: "poles [rad/s] with the derivative observer (report 6.1.1)"
      validation:
        fixed_size<>: [3]
        upper_element_bounds<>: [-0.001]
  luenberger:
    poles:
      type: double_array
      default_value: [-17.0, -40.0, -60.0]
      description: "poles [rad/s] with the Luenberger observer (report 6.2.1)"
      validation:
        fixed_size<>: [3]
        upper_element_bounds<>: [-0.001]
  kalman:
    poles:
      type: double_array
      default_value: [-17.0, -40.0, -60.0]
      description: "poles [rad/s] with the Kalman observer (report 6.3.1)"
      validation:
        fixed_size<>: [3]
        upper_element_bounds<>: [-0.001]
