# Parameters of the recorder node (pantograph_control/recorder_node.py), in
# generate_parameter_library's format (pantograph_common/parameter_schema.py). All are read once,
# when the bag is opened: read-only.
recorder_node:
  path:
    type: string
    default_value: ""
    description: "bag directory (created; must not exist); empty: rosbag2_<date>-<time> in the working directory"
    read_only: true
  storage:
    type: string
    default_value: mcap
    description: "storage plugin (as ros2 bag record -s names it)"
    read_only: true
    validation:
      one_of<>: [[mcap, sqlite3]]
  topics:
    type: string_array
    default_value:
      - /pantograph/joint_states
      - /pantograph/cmd_voltage
      - /pantograph/state_estimate
      - /pantograph/reference/ee
      - /pantograph/reference/joints
      - /pantograph/reference/preview
      - /pantograph/end_effector
      - /pantograph/path
      - /pantograph/controller/state
      - /diagnostics
      - /clock
    description: "topics to record (relative names are in /pantograph; default: every stack topic, DESIGN 4); topics of a type the stack does not name are subscribed when they appear"
    read_only: true
  record_all:
    type: bool
    default_value: false
    description: "also record every other topic that appears (but /rosout and /parameter_events)"
    read_only: true
  depth:
    type: int
    default_value: 1000
    description: "subscription queue depth [messages] (1000 = 1 s at 1 kHz)"
    read_only: true
    validation:
      bounds<>: [1, 1000000]
  discovery_period:
    type: double
    default_value: 0.5
    description: "period of the graph scan for topics not yet subscribed [s]"
    read_only: true
    validation:
      bounds<>: [0.05, 60.0]
  diagnostics_period:
    type: double
    default_value: 1.0
    description: "period of the /diagnostics status (per topic: messages written, publishers matched, messages lost) [s]; 0: none"
    read_only: true
    validation:
      bounds<>: [0.0, 60.0]
  executor:
    type: string
    default_value: events
    description: "executor when run alone"
    read_only: true
    validation:
      one_of<>: [[events, single_threaded]]
