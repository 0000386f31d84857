# fjr-tune defaults (SYSTEM.md §5): the paper's PSO settings and a MATLAB-ga-like GA baseline.
# Overlay with `fjr-tune --config FILE` (a file with its own `tuning:` section, and optionally
# plant/controller/simulation keys). Command-line options override these values:
# --trials, --seed, --horizon, --particles (PSO swarm and GA population), --iterations
# (PSO iterations and GA generations). Validated strictly: unknown keys, wrong types and
# NaN/inf are errors naming the key path.
tuning:
  trials: 20            # independent trials per algorithm
  seed: 1               # study seed; trial seeds are spawned from it (SeedSequence)
  horizon: null         # CF horizon in s; null = simulation.duration (20 s)
  cost: cf              # cf = CF of (44) (the paper) | robust = ensemble cost (ours, README)
  robust:               # the robust cost (fjr_rt/robust.py): J = (1 - q_weight) mean + q_weight quantile
    scenarios: 8        # per evaluation: quantize on/off x substeps 2/4 x latency 0/1 period
    gain_spread: 0.02   # every tuned gain scaled by U[1 - s, 1 + s) per scenario
    plant_spread: 0.2   # every plant parameter scaled by U[1 - s, 1 + s) (perturbed plants)
    plant_draws: 3      # perturbed plants per ensemble, besides the nominal one
    quantile: 0.9
    q_weight: 0.5
    w_du: 5.0e-3        # rad^2 per V: per-period voltage change, both motors
    w_sat: 0.1          # rad^2 per unit fraction of saturated samples
    seed: 11            # ensembles: SeedSequence(trial seed + this, spawn_key=(call,))
  bounds:               # search box (closed box: a bound itself can be evaluated)
    kp: [0.0, 600.0]
    kd: [0.0, 600.0]
    ki: [0.0, 20.0]
  pso:
    particles: 20
    iterations: 100     # iter_max; nfev = particles * (iterations + 1)
    w1: 0.9             # w = (w1 - w2) ((iter_max - iter)/iter_max)^n + w2
    w2: 0.4
    n: 1.0              # modulation index (not given by the paper)
    c1i: 2.5            # c1 = (c1i - c1f) (iter_max - iter)/iter_max + c1f
    c1f: 0.5
    c2i: 0.5            # c2 = (c2i - c2f) (iter_max - iter)/iter_max + c2f
    c2f: 2.5
    boundary: clamp_zero_velocity   # clamp_zero_velocity | clamp | reflect
    v_max_fraction: null            # null = no velocity clip; else fraction of the box width
    init_velocity_fraction: 0.0     # initial velocities U[-f, f] * box width
  ga:
    population: 20
    generations: 100
    elite: 2
    tournament: 3
    crossover: sbx      # sbx | blend
    crossover_prob: 0.9
    eta_c: 15.0         # SBX distribution index
    blend_alpha: 0.5    # BLX-alpha
    mutation: polynomial  # polynomial | gaussian
    mutation_prob: null   # per variable; null = 1/d
    eta_m: 20.0         # polynomial mutation index
    mutation_scale: 0.1 # gaussian sigma as a fraction of the box width
