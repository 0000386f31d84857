# afc_ff (afc_ff) tuned under the robust cost by scripts/robust_study.py: PSO 10 particles x 15 iterations (nfev 160), seed 1,
# 8 scenarios per candidate (robust settings: {"scenarios": 8, "gain_spread": 0.02, "plant_spread": 0.2, "plant_draws": 3, "quantile": 0.9, "q_weight": 0.5, "w_du": 0.005, "w_sat": 0.1, "seed": 11}).
# Robust cost J = 0.005650633803552883; wall 166 s.
# Use: fjr-sim --case 2 --config configs/gains/afc_ff_robust.yaml
controller:
  kind: afc_ff
  ts: 0.001
  gains:
    kp: 0.6103657220284489
    kd: 0.2623133404418495
    ki: 2.251094017890158
  gamma1: 17.544116721176355
  kb_nominal: 0.26
  sigma: 0.5
  u_max: 40.0
  derivative_cutoff_hz: 200.0
  inner_derivative_cutoff_hz: 0.5
  gear_nominal: 0.01
  leakage: 0.24259548721581753
  theta_box: 39.32580199304335
  slew_rate: 0.0
  anti_windup: true
  gravity_feedforward: true
simulation:
  command_delay: 0
