# fbl (fbl) tuned under the robust cost by scripts/robust_study.py: PSO 10 particles x 15 iterations (nfev 160), seed 1,
# 8 scenarios per candidate (robust settings: {"scenarios": 8, "gain_spread": 0.02, "plant_spread": 0.2, "plant_draws": 3, "quantile": 0.9, "q_weight": 0.5, "w_du": 0.005, "w_sat": 0.1, "seed": 11}).
# Robust cost J = 0.23203207172074963; wall 134 s.
# Use: fjr-sim --case 2 --config configs/gains/fbl_robust.yaml
controller:
  kind: fbl
  gains:
    kp: 577.8428840413396
    kd: 402.78095263332364
    ki: 13.770663183072111
  fbl_alpha: 219.2173964208608
