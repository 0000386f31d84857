# afc (afc) tuned by `fjr-compare --tune`: PSO 20 particles x 100 iterations (nfev 2020), seed 1,
# cost effort (w_u2=0.0001, w_du=0.01) on the nominal plant, 20 s reference.
# Result: cost 0.282611; CF 0.234088, max|E| 0.4927 / 0.4424 rad, saturated 0.1 %, mean|du| 2.94 V/period.
# Use: fjr-sim --case 2 --gains configs/gains/afc_effort.yaml
controller:
  kind: afc
  gains:
    kp: 75.85354239335925
    kd: 4.96931960536453
    ki: 19.648334356552066
