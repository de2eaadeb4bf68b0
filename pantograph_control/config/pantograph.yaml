# Parameters of the whole stack, one file for every node (ROS 2 params-file format).
# Used by bringup and by each node alone:
#   install/<pkg>/lib/<pkg>/<node> --ros-args --params-file pantograph_control/config/pantograph.yaml
# SI units: m, rad, V, s. Angles of the safe workspace in rad (report section 3, DESIGN section 6).
/**:
  ros__parameters:
    rate: 500.0              # loop rate of the driver, observer, controller [Hz] (the trajectory generator: its own,
                             # below): 1 kHz does not hold in real time on a 2-vCPU machine (BENCHMARKS.md)
    bar_length: 0.1524       # linkage bar length L_b [m] (DESIGN 6: measure yours)

/pantograph/simulator:
  ros__parameters:
    mode: realtime           # realtime (steady-clock timer) or lockstep (deterministic, /clock)
    auto_enable: true        # the simulator starts enabled
    voltage_limit: 10.0      # [V]
    slew_rate: 5000.0        # [V/s]: 10 V per 2 ms tick (the MPC's full swing in 2 ticks)
    watchdog_periods: 20     # 0 V after 20 periods (40 ms at 500 Hz) without a command
    max_command_age: 0.05    # [s]
    joint_min: [-1.2, -1.2]  # [rad]
    joint_max: [1.2, 1.2]    # [rad]
    max_catch_up_periods: 40 # realtime: a late tick advances the plant by the periods elapsed, at most 40
    sim:
      gain: [1.53, 1.53]              # K [rad/(V s)] (report 4.3)
      time_constant: [0.0439, 0.0439] # tau [s]
      delay: [0.01, 0.01]             # d [s]
      dead_zone: [0.25, 0.25]         # static friction at rest [V] (report 4.2.5)
      measurement_noise_std: 0.0      # [rad] (the encoder's quantisation is on)
      seed: 0

/pantograph/driver:
  ros__parameters:
    backend: quanser
    mode: realtime
    auto_enable: false       # on hardware, enable explicitly: driver/enable true
    voltage_limit: 10.0
    slew_rate: 5000.0
    watchdog_periods: 20
    max_command_age: 0.05
    joint_min: [-1.2, -1.2]
    joint_max: [1.2, 1.2]
    quanser:
      board_type: q2_usb
      board_identifier: "0"
      # amplifier_gain: required, no default: the VoltPAQ's gain switch [V/V] (Quanser's SRV02
      #   setup uses 1, K_AMP = 1). Set it here (e.g. amplifier_gain: 1.0) or on the command line
      #   (-p quanser.amplifier_gain:=1.0); README "Bench procedure".
      voltage_signs: [-1.0, -1.0]  # stock SRV02 wiring: a positive DAC voltage decreases the count
      encoder_signs: [1.0, 1.0]    # the encoder defines the angle; check both with driver --check-signs

/pantograph/observer:
  ros__parameters:
    observer: kalman         # derivative | luenberger | kalman
    derivative:
      cutoff: 50.0  # [rad/s] (report 5.4.2)
      damping: 0.9
    luenberger:
      poles: [-400.0, -100.0]
    kalman:
      q: 50.0
      r: 0.1

/pantograph/controller:
  ros__parameters:
    controller: state_feedback_lq   # p | pv | state_feedback_place | state_feedback_lq | mpc
    observer: kalman
    voltage_limit: 10.0
    feedforward: true
    dead_zone_compensation: 0.15    # [V] against the 0.25 V static friction, beyond 0.3 deg of error
    state_publish_rate: 100.0       # [Hz] controller/state by the state_estimate stamps (and on mode
                                    # changes): monitoring, as ros2_control's state_publish_rate;
                                    # cmd_voltage still goes every tick. 0 = every tick (the main job
                                    # sets it for its step metrics and MPC solve-time p99)

/pantograph/ik:
  ros__parameters:
    preview_horizon: 20
    preview_period: 0.005
    reference_lead: 0.025    # [s] on the generator's timed path, reference/joints is the path's reference this
                             # long ahead, stamped then: the controller interpolates at the time its command acts
    max_step_gap: 0.025      # [s] a reference later than this after the previous one starts afresh
                             # (no feed-forward): 5 periods of the generator's 200 Hz
    end_effector_rate: 100.0 # [Hz] end_effector publishing rate by the joint_states stamps
                             # (monitoring; joint_states go every tick); 0 = on every joint_states
                             # (the main job sets it for its tracking errors)

/pantograph/trajectory_generator:
  ros__parameters:
    rate: 200.0              # [Hz] reference/ee, its own rate below the loop's (BENCHMARKS fix 5a):
                             # the ik's feed-forward comes from the timed path, the MPC preview is 200 Hz
    max_velocity: 0.1        # [m/s]
    max_acceleration: 1.0    # [m/s^2]
