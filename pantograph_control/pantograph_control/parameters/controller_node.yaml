# Parameters of the controller node (pantograph_control/controller_node.py), in
# generate_parameter_library's format (pantograph_common/parameter_schema.py). The
# controllers' own parameters are in their plugins' schemas (p.yaml, pv.yaml, ...), declared under
# each plugin's prefix; model.* is model.yaml, shared with the observer node.
controller_node:
  controller:
    type: string
    default_value: state_feedback_lq
    description: "controller plugin in charge (entry-point group pantograph.controllers; ours: p, pv, state_feedback_place, state_feedback_lq, mpc)"
  observer:
    type: string
    default_value: kalman
    description: "observer the design is for, the observer node's (entry-point group pantograph.observers)"
  observer_node:
    type: string
    default_value: observer
    description: "name of the observer node that is asked to switch"
    read_only: true
  rate:
    type: double
    default_value: 1000.0
    description: "rate of state_estimate [Hz] (the driver's rate)"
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
  state_publish_rate:
    type: double
    default_value: 100.0
    description: "controller/state publishing rate [Hz] by the state_estimate stamps (and on mode changes); 0 = every tick"
    validation:
      bounds<>: [0.0, 2000.0]
  voltage_limit:
    type: double
    default_value: 10.0
    description: "command bound [V]"
    validation:
      bounds<>: [0.1, 10.0]
  feedforward:
    type: bool
    default_value: true
    description: "feed-forward from the reference velocity and acceleration"
  delay_compensation:
    type: bool
    default_value: true
    description: "state feedback acts on the state predicted over the loop's dead time (one tick + model.delay) from the applied voltages, with the reference there; false = on the current estimate"
  dead_zone_compensation:
    type: double
    default_value: 0.15
    description: "voltage the linear laws add against static friction [V] (report 4.2.5: the dead zone is 0.25 V; 0 = off)"
    validation:
      bounds<>: [0.0, 2.0]
  dead_zone_threshold:
    type: double
    default_value: 0.005235987755982988
    description: "error above which it is added [rad] (0.3 deg)"
    validation:
      bounds<>: [0.0, 0.5]
