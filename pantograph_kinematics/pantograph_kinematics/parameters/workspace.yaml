# The linkage and its safe workspace (report section 3, DESIGN section 6), declared by the ik and
# the trajectory generator (pantograph_kinematics), in generate_parameter_library's format
# (pantograph_common/parameter_schema.py). Angles in rad: lambda in [10, 150] deg,
# alpha >= 20 deg, theta in [-90, 90] deg (WorkspaceLimits' defaults).
workspace:
  bar_length:
    type: double
    default_value: 0.1524
    description: "linkage bar length L_b [m] (DESIGN 6)"
    read_only: true
    validation:
      bounds<>: [0.01, 1.0]
  lambda_min:
    type: double
    default_value: 0.17453292519943295
    description: "lambda_A, lambda_B lower bound [rad] (report 3)"
    read_only: true
    validation:
      bounds<>: [0.0, 3.141592653589793]
  lambda_max:
    type: double
    default_value: 2.6179938779914944
    description: "lambda_A, lambda_B upper bound [rad] (report 3)"
    read_only: true
    validation:
      bounds<>: [0.0, 3.141592653589793]
  alpha_min:
    type: double
    default_value: 0.3490658503988659
    description: "alpha lower bound [rad] (report 3, DESIGN 6)"
    read_only: true
    validation:
      bounds<>: [0.0, 1.5707963267948966]
  theta_a_min:
    type: double
    default_value: -1.5707963267948966
    description: "theta_a lower limit [rad]"
    read_only: true
    validation:
      bounds<>: [-3.141592653589793, 3.141592653589793]
  theta_a_max:
    type: double
    default_value: 1.5707963267948966
    description: "theta_a upper limit [rad]"
    read_only: true
    validation:
      bounds<>: [-3.141592653589793, 3.141592653589793]
  theta_b_min:
    type: double
    default_value: -1.5707963267948966
    description: "theta_b lower limit [rad]"
    read_only: true
    validation:
      bounds<>: [-3.141592653589793, 3.141592653589793]
  theta_b_max:
    type: double
    default_value: 1.5707963267948966
    description: "theta_b upper limit [rad]"
    read_only: true
    validation:
      bounds<>: [-3.141592653589793, 3.141592653589793]
