# Every built-in default of fjr_rt.config.Config and of the HIL processes' bus: section,
# written out (SI units), each with its valid range. Loading this file changes nothing:
# tests/test_config.py checks that load_config("configs/default.yaml") == Config(), and
# tests/test_ranges.py that every range written here is the one enforced at load.
# Copy it as a starting point for an overlay (--config FILE); keys left out keep these values.
# Per-joint parameters take one value (both joints) or [joint 1, joint 2].
# Ranges: [a, b] closed, (a, b] open at a. A value outside its range, NaN or inf is refused
# at load with one line naming the key. One more limit across keys: a run may have at most
# 5 368 709 control periods (simulation.duration / controller.ts, or --duration / ts): the
# memory budget of a run's records is 1 GiB (25 float64 per period); and periods x substeps
# at most 2e9 RK4 steps. Nominal plant: docs/model.md §1; controller: §3.
plant:
  motor:
    R: [1.26, 1.26]        # armature resistance, ohm; range (0, 1e3]
    Kb: [0.26, 0.26]       # back-emf constant, V s/rad; range (0, 1e2]
    L: [0.001, 0.001]      # armature inductance, H; range (0, 10]
    J: [0.0002, 0.0002]    # rotor inertia, kg m^2; range (0, 1e2]
    B: [0.001, 0.001]      # rotor viscous friction, N m s/rad; range [0, 1e2]
    r: [0.01, 0.01]        # gear ratio link/rotor; range (0, 1]
    K: [500.0, 500.0]      # joint stiffness, N m/rad; range (0, 1e7]
    Km: [0.26, 0.26]       # torque constant, N m/A; range (0, 1e2]
  links:
    l1: 1.0                # m; range (0, 1e2]
    l2: 1.0                # m; range (0, 1e2]
    m1: 10.0               # kg; range (0, 1e4]
    m2: 8.0                # kg; range (0, 1e4]
    g: 9.8                 # m/s^2; range (0, 1e2]
  u_max: 40.0              # drive voltage saturation, V; range (0, 1e3]
  voltage_pulse:           # periodic pulse added to each motor voltage (case 3)
    amplitude: 0.0         # V; range [-1e3, 1e3]
    period: 2.0            # s; range (0, 1e5]
    delay: 0.7             # s; range [0, 1e5]
    width: 0.3             # fraction of the period; range [0, 1]
  tau_d:                   # tau_d_i = cos_amplitude_i cos(omega t) + sin_amplitude_i sin(omega t)
    cos_amplitude: [0.0, 0.0]  # N m; range [-1e4, 1e4]
    sin_amplitude: [0.0, 0.0]  # N m; range [-1e4, 1e4]
    omega: 5.0             # rad/s; range [0, 1e4]
  envelope:                # a state outside it ends a run as diverged
    theta_abs_max: 8.0     # rad; range (0, 1e6]
    theta_m_abs_max: 2048.0  # rad; range (0, 1e9]
    current_abs_max: 500.0 # A; range (0, 1e6]
  scale: {}                # true-plant factors, parameter name -> factor; range (0, 10]
  initial_state: zero      # zero | equilibrium | 10 state values; range [-1e6, 1e6]
controller:
  kind: afc                # afc | cascade_pd | fbl | afc_ff
  ts: 0.001                # control period, s; range [1e-5, 1]
  gains:
    kp: 20.0               # rotor rad per link rad; range [0, 1e6]
    kd: 2.0                # rotor rad s per link rad; range [0, 1e6]
    ki: 10.0               # rotor rad per link rad s; range [0, 1e6]
  gamma1: 200.0            # adaptation gain; range (0, 1e9]
  kb_nominal: 0.26         # Kb used by the controller, V s/rad; range (0, 1e2]
  sigma: 0.5               # width of the Z membership function; range (0, 1e2]
  u_max: 40.0              # controller-side saturation, V; range (0, 1e3]
  derivative_cutoff_hz: 0.0        # low-pass on dE/dt, Hz (0 = raw difference); range [0, 1e6]
  inner_derivative_cutoff_hz: 0.0  # low-pass on de/dt, Hz (0 = raw difference); range [0, 1e6]
  inner_kp: 2.0            # cascade_pd: V per rotor rad; range [0, 1e6]
  inner_kd: 0.02           # cascade_pd: V s per rotor rad; range [0, 1e6]
  r_nominal: 1.26          # fbl: nominal armature resistance, ohm; range [0, 1e3]
  l_nominal: 0.001         # fbl: nominal inductance, H; range [0, 10]
  fbl_alpha: 50.0          # fbl: alpha of law (12), 1/s; range [0, 1e6]
  gear_nominal: 0.01       # afc_ff: nominal gear ratio of the reference feed-forward; range (0, 1]
  leakage: 0.0             # afc_ff: sigma-modification of the adaptation, 1/s; range [0, 1e3]
  theta_box: 0.0           # afc_ff: projection box |Theta_l| <= box, V (0 = none); range [0, 1e3]
  slew_rate: 0.0           # afc_ff: voltage slew-rate limit, V/s (0 = none); range [0, 1e9]
  anti_windup: true        # afc_ff: conditional integration while the command is saturated
  gravity_feedforward: false  # afc_ff: add g(theta_d)/(K r) of the nominal plant to theta_md
simulation:
  duration: 20.0           # s; range (0, 1e5]
  substeps: 2              # RK4 steps per control period; range [1, 1000]
  quantize: true           # sensor and command quantization
  command_delay: 0         # extra control periods before a command applies; range [0, 1]
  trajectory:              # theta_d(t) = amplitude (1 - cos(pi t / half_period))
    amplitude: [1.0, 1.0]  # rad; range [-1e2, 1e2]
    half_period: 20.0      # s; range (0, 1e5]
bus:                       # fjr-controller and fjr-emulator (fjr_rt/runtime/options.py)
  interface: ""            # python-can interface ("" = command line / env / config files / socketcan)
  channel: ""              # python-can channel ("" = as for interface)
  bitrate: 1000000         # bit/s, for the bus-load budget; range [1e3, 1e7]
  startup_timeout: 10.0    # s without a peer before FAULT; range (0, 3600]
  lockstep_timeout: 0.5    # s to wait for the lock-step reply before FAULT; range (0, 60]
  watchdog_periods: 3      # control periods without fresh valid data before the safe state; range [1, 1e5]
  heartbeat_period: 0.1    # s; range [1e-3, 10]
  session_timeout: 1.0     # s without a frame of the bound session before the emulator releases it; range (0, 3600]
  max_delta_counter: 2     # E2E: largest accepted counter gap; range [1, 14]
  emulator_step: 0.0       # s, real-time emulator step (0 = the control period, else >= ts/1000); range [0, 1]
  prepare_ahead: true      # real time: a cycle's work is done when its input arrives (controller: a feedback set; emulator: a command); the deadline sends it if its inputs are unchanged
  on_drive_fault: fault    # fault | reenable
  on_foreign_sender: log   # a frame with one of this process's own IDs that it did not send: log | fault
  rt_priority: 50          # SCHED_FIFO priority in real-time mode; range [1, 99]
  lock_memory: true        # mlockall in real-time mode
  idle_poll: false         # real-time mode: keep every CPU the node may use from halting (a SCHED_IDLE busy loop each; 100 % CPU)
  auth_key_file: ""        # shared key file (mode 0600, not group/other-readable): authenticate every frame (CAN FD); "" = off
