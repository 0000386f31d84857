# fjr-tune defaults (docs/model.md §5): the paper's PSO settings and a MATLAB-ga-like GA baseline.
# Overlay with `fjr-tune --config FILE` (a file with its own `tuning:` section, and optionally
# plant/controller/simulation keys). Command-line options override these values:
# --trials, --seed, --horizon, --particles (PSO swarm and GA population), --iterations
# (PSO iterations and GA generations). Validated strictly: unknown keys, wrong types and
# NaN/inf, values outside the range written beside each value are errors naming the key
# path. A trial may evaluate at most 1e7 closed loops (particles x (iterations + 1)).
tuning:
  trials: 20                # independent trials per algorithm; range [1, 1e4]
  seed: 1                   # study seed; trial seeds are spawned from it (SeedSequence); range [0, 1e18]
  horizon: null             # CF horizon in s; null = simulation.duration (20 s); range (0, 1e5]
  cost: cf                  # cf = CF of (44) (the paper) | robust = ensemble cost (ours, README)
  robust:                   # the robust cost (fjr_rt/robust.py): J = (1 - q_weight) mean + q_weight quantile
    scenarios: 8            # per evaluation: quantize on/off x substeps 2/4 x latency 0/1 period; range [1, 1e4]
    gain_spread: 0.02       # every tuned gain scaled by U[1 - s, 1 + s) per scenario; range [0, 0.5]
    plant_spread: 0.2       # every plant parameter scaled by U[1 - s, 1 + s); range [0, 0.9]
    plant_draws: 3          # perturbed plants per ensemble, besides the nominal one; range [0, 1e4]
    quantile: 0.9           # range [0, 1]
    q_weight: 0.5           # range [0, 1]
    w_du: 5.0e-3            # rad^2 per V: per-period voltage change, both motors; range [0, 1e6]
    w_sat: 0.1              # rad^2 per unit fraction of saturated samples; range [0, 1e6]
    seed: 11                # ensembles: SeedSequence(trial seed + this, spawn_key=(call,)); range [0, 1e18]
  bounds:               # search box (closed box: a bound itself can be evaluated); each end: range [0, 1e6]
    kp: [0.0, 600.0]
    kd: [0.0, 600.0]
    ki: [0.0, 20.0]
  pso:
    particles: 20           # range [1, 1000]
    iterations: 100         # iter_max; nfev = particles * (iterations + 1); range [1, 1e5]
    w1: 0.9                 # w = (w1 - w2) ((iter_max - iter)/iter_max)^n + w2; range [-10, 10]
    w2: 0.4                 # range [-10, 10]
    n: 1.0                  # modulation index (not given by the paper); range (0, 100]
    c1i: 2.5                # c1 = (c1i - c1f) (iter_max - iter)/iter_max + c1f; range [0, 100]
    c1f: 0.5                # range [0, 100]
    c2i: 0.5                # c2 = (c2i - c2f) (iter_max - iter)/iter_max + c2f; range [0, 100]
    c2f: 2.5                # range [0, 100]
    boundary: clamp_zero_velocity   # clamp_zero_velocity | clamp | reflect
    v_max_fraction: null    # null = no velocity clip; else fraction of the box width; range (0, 10]
    init_velocity_fraction: 0.0  # initial velocities U[-f, f] * box width; range [0, 10]
  ga:
    population: 20          # range [2, 1000]
    generations: 100        # range [1, 1e5]
    elite: 2                # range [0, 1000], < population
    tournament: 3           # range [1, 1000]
    crossover: sbx      # sbx | blend
    crossover_prob: 0.9     # range [0, 1]
    eta_c: 15.0             # SBX distribution index; range [0, 1e3]
    blend_alpha: 0.5        # BLX-alpha; range [0, 10]
    mutation: polynomial  # polynomial | gaussian
    mutation_prob: null     # per variable; null = 1/d; range [0, 1]
    eta_m: 20.0             # polynomial mutation index; range [0, 1e3]
    mutation_scale: 0.1     # gaussian sigma as a fraction of the box width; range (0, 10]
