# Parameters of the open_loop node (pantograph_control/open_loop_node.py), in
# generate_parameter_library's format (pantograph_common/parameter_schema.py). Per joint:
# [servo_a, servo_b]. All fixed for the experiment (read-only).
open_loop_node:
  profile:
    type: string
    default_value: square
    description: "voltage profile"
    read_only: true
    validation:
      one_of<>: [[square, sine, zero]]
  amplitude:
    type: double_array
    default_value: [1.0, 0.0]
    description: "amplitude per joint [V]"
    read_only: true
    validation:
      fixed_size<>: [2]
      element_bounds<>: [-10.0, 10.0]
  period:
    type: double_array
    default_value: [0.5, 0.5]
    description: "square-wave period per joint [s]"
    read_only: true
    validation:
      fixed_size<>: [2]
      element_bounds<>: [0.001, 3600.0]
  omega:
    type: double_array
    default_value: [1.53, 1.53]
    description: "sine angular frequency per joint [rad/s]"
    read_only: true
    validation:
      fixed_size<>: [2]
  duration:
    type: double
    default_value: 4.0
    description: "length of the experiment [s]; 0 V afterwards"
    read_only: true
    validation:
      bounds<>: [0.0, 3600.0]
  thread_priority:
    type: int
    default_value: 50
    description: "real time: SCHED_FIFO priority of the node's process once built (1-99, ros2_control's 50; 0 = the normal scheduler); refused, or the process beyond 80 % of the kernel's real-time budget: a WARN, normal scheduling (pantograph_common/realtime_scheduling.py)"
    read_only: true
    validation:
      bounds<>: [0, 99]
  executor:
    type: string
    default_value: events
    description: "executor when run alone"
    read_only: true
