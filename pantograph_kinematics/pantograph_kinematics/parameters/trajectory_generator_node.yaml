# Parameters of the trajectory generator node (pantograph_kinematics/trajectory_generator_node.py),
# in generate_parameter_library's format (pantograph_common/parameter_schema.py); the node also
# declares the linkage and workspace parameters (workspace.yaml). The limits, the sample period, the
# hold time, the measurement timeout and the job.* values are read when they are used (a change
# applies to the next path or job, or the next check).
trajectory_generator_node:
  rate:
    type: double
    default_value: 1000.0
    description: "reference/ee publishing rate [Hz] (the stack runs it at 200 Hz, below the loop rate: pantograph.yaml)"
    read_only: true
    validation:
      bounds<>: [1.0, 2000.0]
  max_velocity:
    type: double
    default_value: 0.1
    description: "default end-effector speed limit [m/s] (a PathSpec's own limit overrides it)"
    validation:
      bounds<>: [0.0001, 2.0]
  max_acceleration:
    type: double
    default_value: 1.0
    description: "default end-effector acceleration limit [m/s^2] (a PathSpec's own limit overrides it)"
    validation:
      bounds<>: [0.001, 50.0]
  path_sample_period:
    type: double
    default_value: 0.005
    description: "spacing of the poses published on path, and of a CNC job's plan [s]"
    validation:
      bounds<>: [0.0001, 1.0]
  hold_time:
    type: double
    default_value: 0.05
    description: "after a path's end or a stop the rest point is published this long [s], then nothing: a reference published by hand is then followed"
    validation:
      bounds<>: [0.0, 10.0]
  measurement_timeout:
    type: double
    default_value: 0.5
    description: "a path stops (holding where the end effector was last measured) when no joint_states came for this long [s]; 0 = never"
    validation:
      bounds<>: [0.0, 60.0]
  executor:
    type: string
    default_value: events
    description: "executor when run alone"
    read_only: true
    validation:
      one_of<>: [[events, single_threaded]]
  job:
    feedback_period:
      type: double
      default_value: 0.02
      description: "execute_job: period of the feedback and of the checks for cancel, pause and a phase's end [s of node time]"
      validation:
        bounds<>: [0.001, 1.0]
    approach_tolerance:
      type: double
      default_value: 0.0003
      description: "execute_job: in position: after the approach, and before the tool goes down, the job goes on once the end effector is this near the point [m] (about one encoder count at the tip)"
      validation:
        bounds<>: [0.00001, 0.01]
    approach_timeout:
      type: double
      default_value: 1.0
      description: "execute_job: longest in-position wait; then the job goes on wherever the end effector is [s]"
      validation:
        bounds<>: [0.0, 60.0]
