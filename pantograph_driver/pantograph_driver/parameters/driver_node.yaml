# Parameters of the servo driver node (pantograph_driver/driver_node.py; the simulator,
# pantograph_sim/simulator_node.py, adds its clock's: pantograph_sim/parameters/simulator_node.yaml),
# in generate_parameter_library's format (pantograph_common/parameter_schema.py). The backend's own
# parameters (`<backend>.*`, e.g. `quanser.*`) are declared from its constructor. Per joint:
# [servo_a, servo_b].
driver_node:
  backend:
    type: string
    default_value: quanser
    description: "servo backend: an installed pantograph.backends entry point ('quanser': the Quanser Q2-USB)"
    read_only: true
    validation:
      not_empty<>: []
  rate:
    type: double
    default_value: 1000.0
    description: "loop rate [Hz]"
    read_only: true
    validation:
      bounds<>: [10.0, 2000.0]
  mode:
    type: string
    default_value: realtime
    description: "'realtime' (steady-clock timer); 'lockstep' is the simulator's"
    read_only: true
    validation:
      one_of<>: [[realtime]]
  auto_enable:
    type: bool
    default_value: false
    description: "enable the motors at start (else call driver/enable)"
    read_only: true
  arm_hardware_watchdog:
    type: bool
    default_value: true
    description: "arm the card's own watchdog (0 V on expiry) when the loop starts"
    read_only: true
  check_signs:
    type: bool
    default_value: false
    description: "before the loop: a voltage pulse per joint checks the signs and the amplifier gain; enable refused if they disagree"
    read_only: true
  sign_check:
    pulse_voltage:
      type: double
      default_value: 1.0
      description: "sign check: motor voltage of each pulse [V]"
      read_only: true
      validation:
        bounds<>: [0.3, 3.0]
    pulse_time:
      type: double
      default_value: 0.2
      description: "sign check: longest pulse [s] (it ends early past 0.2 rad)"
      read_only: true
      validation:
        bounds<>: [0.02, 2.0]
  velocity_filter_cutoff:
    type: double
    default_value: 200.0
    description: "cutoff of the joint_states velocity filter [rad/s]"
    read_only: true
    validation:
      bounds<>: [1.0, 10000.0]
  max_catch_up_periods:
    type: int
    default_value: 40
    description: "realtime, simulated plant: most plant periods advanced in one late tick (40 = the card watchdog's time at the defaults)"
    read_only: true
    validation:
      bounds<>: [1, 100000]
  diagnostics_rate:
    type: double
    default_value: 1.0
    description: "/diagnostics publishing rate [Hz]"
    read_only: true
    validation:
      bounds<>: [0.1, 50.0]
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
    description: "executor when run alone: 'events' or 'single_threaded'"
    read_only: true
    validation:
      one_of<>: [[events, single_threaded]]
  voltage_limit:
    type: double
    default_value: 10.0
    description: "output clamp [V] (at most the hard 10 V)"
    validation:
      bounds<>: [0.1, 10.0]
  slew_rate:
    type: double
    default_value: 5000.0
    description: "output slew-rate limit [V/s] (5 V per ms)"
    validation:
      bounds<>: [1.0, 1000000.0]
  watchdog_periods:
    type: int
    default_value: 20
    description: "0 V after this many periods without a valid command"
    validation:
      bounds<>: [1, 10000]
  max_command_age:
    type: double
    default_value: 0.05
    description: "reject commands older than this [s]"
    validation:
      bounds<>: [0.0005, 10.0]
  writer_timeout:
    type: double
    default_value: 0.5
    description: "two writers on cmd_voltage: 0 V until no second answer to a tick came for this long [s]"
    read_only: true
    validation:
      bounds<>: [0.001, 10.0]
  joint_min:
    type: double_array
    default_value: [-1.2, -1.2]
    description: "joint lower limits [rad]"
    validation:
      fixed_size<>: [2]
  joint_max:
    type: double_array
    default_value: [1.2, 1.2]
    description: "joint upper limits [rad]"
    validation:
      fixed_size<>: [2]
  workspace_guard:
    type: bool
    default_value: true
    description: "latch an e-stop when the pose leaves the safe workspace"
    read_only: true
  bar_length:
    type: double
    default_value: 0.1524
    description: "linkage bar length L_b [m] (workspace guard; report section 2: 6 in)"
    read_only: true
    validation:
      bounds<>: [0.01, 1.0]
