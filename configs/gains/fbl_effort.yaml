# fbl (fbl) tuned by `fjr-compare --tune`: PSO 20 particles x 100 iterations (nfev 2020), seed 1,
# cost effort (w_u2=0.0001, w_du=0.01) on the nominal plant, 20 s reference.
# Result: cost 0.384512; CF 0.0546525, max|E| 0.3468 / 0.2934 rad, saturated 99.8 %, mean|du| 1.04 V/period.
# Use: fjr-sim --case 2 --gains configs/gains/fbl_effort.yaml
controller:
  kind: fbl
  gains:
    kp: 600.0
    kd: 289.9693304081561
    ki: 18.86379462483691
  fbl_alpha: 254.22906064485738
