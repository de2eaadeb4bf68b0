# Luenberger observer (report 6.2.1), plugin "luenberger", parameters under luenberger.
luenberger:
  poles:
    type: double_array
    default_value: [-400.0, -100.0]
    description: "observer poles [rad/s] (report 6.2.1)"
    validation:
      fixed_size<>: [2]
      upper_element_bounds<>: [-0.001]
