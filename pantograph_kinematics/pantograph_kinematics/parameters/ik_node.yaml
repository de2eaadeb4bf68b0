# Parameters of the ik node (pantograph_kinematics/ik_node.py), in generate_parameter_library's
# format (pantograph_common/parameter_schema.py); the node also declares the linkage and
# workspace parameters (workspace.yaml).
ik_node:
  preview_horizon:
    type: int
    default_value: 20
    description: "reference/preview length [samples]"
    validation:
      bounds<>: [1, 1000]
  preview_period:
    type: double
    default_value: 0.005
    description: "reference/preview spacing [s] (the MPC period)"
    validation:
      bounds<>: [0.0001, 1.0]
  reference_lead:
    type: double
    default_value: 0.025
    description: "on the generator's timed path, reference/joints is the path's reference this long after the reference/ee, stamped then [s]: the controller interpolates between references at the time its command acts (a tick and the model's delay on, 12 ms at 500 Hz, after a reference up to a generator period and the topics' latency old) instead of carrying the last one forward across a corner (0 = at the reference/ee's time)"
    validation:
      bounds<>: [0.0, 0.1]
  max_step_gap:
    type: double
    default_value: 0.01
    description: "a reference later than this after the previous one is a new set point [s]"
    validation:
      bounds<>: [0.0001, 10.0]
  max_joint_speed:
    type: double
    default_value: 20.0
    description: "faster implied joint motion is a set-point jump [rad/s]"
    validation:
      bounds<>: [0.1, 1000.0]
  marker_rate:
    type: double
    default_value: 20.0
    description: "linkage marker rate [Hz] (0 = none)"
    validation:
      bounds<>: [0.0, 100.0]
  end_effector_rate:
    type: double
    default_value: 100.0
    description: "end_effector publishing rate [Hz], by the joint_states stamps (0 = on every joint_states)"
    validation:
      bounds<>: [0.0, 2000.0]
  executor:
    type: string
    default_value: events
    description: "executor when run alone"
    read_only: true
    validation:
      one_of<>: [[events, single_threaded]]
