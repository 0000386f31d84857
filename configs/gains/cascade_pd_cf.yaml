# cascade_pd (cascade_pd) tuned by `fjr-compare --tune`: PSO 20 particles x 100 iterations (nfev 2020), seed 1,
# cost CF on the nominal plant, 20 s reference.
# Result: cost 0.0381325; CF 0.0381325, max|E| 0.3211 / 0.2044 rad, saturated 56.1 %, mean|du| 82 V/period.
# Use: fjr-sim --case 2 --gains configs/gains/cascade_pd_cf.yaml
controller:
  kind: cascade_pd
  gains:
    kp: 600.0
    kd: 599.1579876320113
    ki: 20.0
  inner_kp: 10.258250737534704
  inner_kd: 0.4923977297570316
