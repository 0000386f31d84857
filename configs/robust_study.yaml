# The robust study (ours, README "Deployable configuration"): every controller tuned by the
# same PSO (paper constants) with the same budget and seed under the robust cost
# (fjr_rt/robust.py), then compared on the trade-off figure. Run:
#   python scripts/robust_study.py            (writes configs/gains/<controller>_robust.yaml,
#                                              docs/figures/robust/)
# The budget is reduced (10 particles x 15 iterations x 8 scenarios per candidate) to fit a
# shared 2-core machine; the paper's budget is 20 x 100.
compare:
  costs: [robust]
  pso: {particles: 10, iterations: 15, seed: 1}
  robust:
    scenarios: 8
    gain_spread: 0.02
    plant_spread: 0.2
    plant_draws: 3
    quantile: 0.9
    q_weight: 0.5
    w_du: 5.0e-3
    w_sat: 0.1
    seed: 11
  controllers:
    afc_ff:                # ours: fixed structure from configs/recommended.yaml, tuned gains
      kind: afc_ff
      base: configs/recommended.yaml
      bounds: {kp: [0.0, 3.0], kd: [0.0, 1.0], ki: [0.0, 3.0], gamma1: [1.0, 60.0],
               leakage: [0.0, 0.5], theta_box: [5.0, 40.0]}
