# Parameters of the observer node (pantograph_control/observer_node.py), in
# generate_parameter_library's format (pantograph_common/parameter_schema.py). The observers'
# own parameters are in their plugins' schemas (derivative.yaml, luenberger.yaml, kalman.yaml);
# model.* is model.yaml, shared with the controller node.
observer_node:
  observer:
    type: string
    default_value: kalman
    description: "observer plugin in charge (entry-point group pantograph.observers; ours: derivative, luenberger, kalman)"
  rate:
    type: double
    default_value: 1000.0
    description: "rate of joint_states [Hz] (the driver's rate)"
    read_only: true
    validation:
      bounds<>: [10.0, 2000.0]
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
