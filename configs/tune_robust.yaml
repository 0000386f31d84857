# fjr-tune under the robust cost for the afc_ff controller (ours). The controller section is
# configs/recommended.yaml's; the tuner replaces its kp, kd, ki. Run:
#   fjr-tune --config configs/tune_robust.yaml --algo pso --trials 1 [--realtime-check]
controller:
  kind: afc_ff
  ts: 0.001
  gains: {kp: 0.7, kd: 0.3, ki: 0.8}   # link rad per link rad (, s, 1/s); divided by r
  gamma1: 16.0
  kb_nominal: 0.26
  sigma: 0.5
  u_max: 40.0
  derivative_cutoff_hz: 200.0        # low-pass on dE/dt
  inner_derivative_cutoff_hz: 0.5    # low-pass on de/dt (the fuzzy input)
  gear_nominal: 0.01
  leakage: 0.15                      # sigma-modification, 1/s
  theta_box: 25.0                    # |Theta_l| <= 25 V
  slew_rate: 0.0                     # no slew limit needed
  anti_windup: true
  gravity_feedforward: true
simulation:
  command_delay: 0
tuning:
  cost: robust
  bounds: {kp: [0.0, 3.0], kd: [0.0, 1.0], ki: [0.0, 3.0]}
