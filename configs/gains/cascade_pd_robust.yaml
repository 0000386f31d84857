# cascade_pd (cascade_pd) tuned under the robust cost by scripts/robust_study.py: PSO 10 particles x 15 iterations (nfev 160), seed 1,
# 8 scenarios per candidate (robust settings: {"scenarios": 8, "gain_spread": 0.02, "plant_spread": 0.2, "plant_draws": 3, "quantile": 0.9, "q_weight": 0.5, "w_du": 0.005, "w_sat": 0.1, "seed": 11}).
# Robust cost J = 0.1386258232992731; wall 97 s.
# Use: fjr-sim --case 2 --config configs/gains/cascade_pd_robust.yaml
controller:
  kind: cascade_pd
  gains:
    kp: 381.8803346195299
    kd: 74.99088901201115
    ki: 5.6413935454111455
  inner_kp: 2.694198647720774
  inner_kd: 0.05434718067601797
