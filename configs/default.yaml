# Every built-in default of fjr_rt.config.Config, written out (SI units).
# Loading this file changes nothing: tests/test_config.py checks that
# load_config("configs/default.yaml") == Config(). Copy it as a starting point for an
# overlay (--config FILE); keys left out keep these values. Per-joint parameters take one
# value (both joints) or [joint 1, joint 2]. Nominal plant: SYSTEM.md §1; controller: §3.
plant:
  motor:
    R: [1.26, 1.26]
    Kb: [0.26, 0.26]
    L: [0.001, 0.001]
    J: [0.0002, 0.0002]
    B: [0.001, 0.001]
    r: [0.01, 0.01]
    K: [500.0, 500.0]
    Km: [0.26, 0.26]
  links: {l1: 1.0, l2: 1.0, m1: 10.0, m2: 8.0, g: 9.8}
  u_max: 40.0
  voltage_pulse: {amplitude: 0.0, period: 2.0, delay: 0.7, width: 0.3}
  tau_d:
    cos_amplitude: [0.0, 0.0]
    sin_amplitude: [0.0, 0.0]
    omega: 5.0
  envelope: {theta_abs_max: 8.0, theta_m_abs_max: 2048.0, current_abs_max: 500.0}
  scale: {}
  initial_state: zero
controller:
  kind: afc
  ts: 0.001
  gains: {kp: 20.0, kd: 2.0, ki: 10.0}
  gamma1: 200.0
  kb_nominal: 0.26
  sigma: 0.5
  u_max: 40.0
  derivative_cutoff_hz: 0.0
  inner_derivative_cutoff_hz: 0.0
  inner_kp: 2.0
  inner_kd: 0.02
  r_nominal: 1.26
  l_nominal: 0.001
  fbl_alpha: 50.0
simulation:
  duration: 20.0
  substeps: 2
  quantize: true
  trajectory:
    amplitude: [1.0, 1.0]
    half_period: 20.0
