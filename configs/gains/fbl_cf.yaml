# fbl (fbl) tuned by `fjr-compare --tune`: PSO 20 particles x 100 iterations (nfev 2020), seed 1,
# cost CF on the nominal plant, 20 s reference.
# Result: cost 0.0381956; CF 0.0381956, max|E| 0.3221 / 0.2019 rad, saturated 77.7 %, mean|du| 62.6 V/period.
# Use: fjr-sim --case 2 --gains configs/gains/fbl_cf.yaml
controller:
  kind: fbl
  gains:
    kp: 599.9919292990123
    kd: 529.5158034987905
    ki: 20.0
  fbl_alpha: 19.742433659900698
