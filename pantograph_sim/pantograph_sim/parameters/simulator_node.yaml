# Parameters the simulator node (pantograph_sim/simulator_node.py) adds to the servo driver's
# (pantograph_driver/parameters/driver_node.yaml): its clock, lockstep, and the timing faults
# injected in it; `backend` and `mode` replace the driver's. generate_parameter_library's format
# (pantograph_common/parameter_schema.py).
simulator_node:
  backend:
    type: string
    default_value: sim
    description: "servo backend: a simulated one, an installed pantograph.backends entry point ('sim': the simulated plant)"
    read_only: true
    validation:
      not_empty<>: []
  mode:
    type: string
    default_value: realtime
    description: "'realtime' (steady-clock timer) or 'lockstep' (simulated backend only: a tick per answered command)"
    read_only: true
    validation:
      one_of<>: [[realtime, lockstep]]
  lockstep_timeout:
    type: double
    default_value: 0.2
    description: "lockstep: repeat (or advance) a tick after this many wall seconds without a command [s]"
    read_only: true
    validation:
      bounds<>: [0.001, 10.0]
  lockstep_retries:
    type: int
    default_value: 10
    description: "lockstep: repeats of an unanswered tick before advancing without a command"
    read_only: true
    validation:
      bounds<>: [0, 10000]
  timing_faults:
    latency_ticks:
      type: int
      default_value: 0
      description: "timing fault (lockstep with a simulated backend only): extra latency of every command [ticks]"
      read_only: true
      validation:
        bounds<>: [0, 100]
    loss:
      type: double
      default_value: 0.0
      description: "timing fault: fraction of commands lost"
      read_only: true
      validation:
        bounds<>: [0.0, 1.0]
    jitter:
      type: double
      default_value: 0.0
      description: "timing fault: fraction of commands jitter_ticks late"
      read_only: true
      validation:
        bounds<>: [0.0, 1.0]
    jitter_ticks:
      type: int
      default_value: 1
      description: "timing fault: extra latency of a jittered command [ticks]"
      read_only: true
      validation:
        bounds<>: [1, 100]
    stall_start:
      type: double
      default_value: 0.0
      description: "timing fault: simulated time the controller stalls at [s]"
      read_only: true
      validation:
        bounds<>: [0.0, 1000000000.0]
    stall_ticks:
      type: int
      default_value: 0
      description: "timing fault: length of the stall [ticks] (0: none)"
      read_only: true
      validation:
        bounds<>: [0, 100000]
    seed:
      type: int
      default_value: 0
      description: "timing fault: seed of loss and jitter"
      read_only: true
