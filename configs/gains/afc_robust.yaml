# afc (afc) tuned under the robust cost by scripts/robust_study.py: PSO 10 particles x 15 iterations (nfev 160), seed 1,
# 8 scenarios per candidate (robust settings: {"scenarios": 8, "gain_spread": 0.02, "plant_spread": 0.2, "plant_draws": 3, "quantile": 0.9, "q_weight": 0.5, "w_du": 0.005, "w_sat": 0.1, "seed": 11}).
# Robust cost J = 0.24965116170618623; wall 146 s.
# Use: fjr-sim --case 2 --config configs/gains/afc_robust.yaml
controller:
  kind: afc
  gains:
    kp: 167.94544009739235
    kd: 9.304079555867375
    ki: 20.0
