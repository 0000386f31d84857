# fjr-compare defaults (docs/model.md §6 case 4 and beyond): the comparison controllers, their
# fair tuning, the comparison on cases 1-3 and the Monte-Carlo robustness study.
# Overlay with `fjr-compare --config FILE` (a file with its own `compare:` section); command
# line options override. Validated strictly by fjr_rt.compare (unknown keys are errors).
compare:
  # ---- tuning (fjr-compare --tune) -----------------------------------------------------
  # Every controller is tuned by the same PSO (the paper's constants, docs/model.md §5) with the
  # same budget, seed and cost, on the nominal plant over the 20 s reference.
  costs: [cf, effort]      # cf = CF of (44); effort = CF + w_u2 mean(u^2) + w_du mean|du|
  weights:
    w_u2: 1.0e-4           # range [0, 1e3]; rad^2 per V^2; mean over periods of u1^2 + u2^2
    w_du: 1.0e-2           # range [0, 1e3]; rad^2 per V; mean over periods of |u1_k - u1_k-1| + |u2_k - u2_k-1|
  pso:
    particles: 20          # range [1, 1000]
    iterations: 100        # range [1, 1e5]; nfev = particles * (iterations + 1) per controller and cost
    seed: 1                # range [0, 1e18]
  gains_dir: configs/gains # tuned results: <gains_dir>/<controller>_<cost>.yaml
  controllers:             # name -> controller kind and PSO search box of its parameters
                           # (each end of a box: range [0, 1e6])
    afc:                   # the paper's controller: only the outer PID is tuned (gamma1 = 200)
      kind: afc
      bounds: {kp: [0.0, 600.0], kd: [0.0, 600.0], ki: [0.0, 20.0]}
    cascade_pd:            # same PID outer loop, PD voltage loop on the rotor angle
      kind: cascade_pd
      bounds: {kp: [0.0, 600.0], kd: [0.0, 600.0], ki: [0.0, 20.0],
               inner_kp: [0.0, 50.0], inner_kd: [0.0, 0.5]}
    fbl:                   # same PID outer loop, feedback-linearizing law (12), nominal model
      kind: fbl
      bounds: {kp: [0.0, 600.0], kd: [0.0, 600.0], ki: [0.0, 20.0], fbl_alpha: [0.0, 1000.0]}
  # ---- comparison (fjr-compare) --------------------------------------------------------
  # Case 1 keeps the case's hand-set outer gains (kp = 20, kd = 2, ki = 10) and uses each
  # controller's tuned inner parameters; cases 2 and 3 use all tuned parameters.
  # case1_gains: tuned uses the tuned outer gains in case 1 too.
  case1_gains: case        # case | tuned
  paper_reference: true    # also run the AFC with the paper's published gains (configs/gains/paper.yaml)
  out: runs/compare        # default output; make compare-figures regenerates docs/figures/compare
  # ---- Monte Carlo (fjr-compare --montecarlo) -----------------------------------------
  montecarlo:
    draws: 100             # range [1, 1e5]
    seed: 2024             # range [0, 1e18]
    spread: 0.2            # range [0, 1); each factor uniform in [1 - spread, 1 + spread)
    # perturbed parameters; motor ones independently per joint
    parameters: [R, Kb, L, J, B, r, K, Km, m1, m2, l1, l2]
    disturbances: false    # true: also the case-3 voltage pulse and tau_d
    lost_tracking_rad: 1.0 # range (0, 1e3]; a stable run with max |E| above this counts as "lost tracking"
