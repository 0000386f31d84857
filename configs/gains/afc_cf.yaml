# afc (afc) tuned by `fjr-compare --tune`: PSO 20 particles x 100 iterations (nfev 2020), seed 1,
# cost CF on the nominal plant, 20 s reference.
# Result: cost 0.0953; CF 0.0953, max|E| 0.3397 / 0.3041 rad, saturated 63.9 %, mean|du| 52.7 V/period.
# Use: fjr-sim --case 2 --gains configs/gains/afc_cf.yaml
controller:
  kind: afc
  gains:
    kp: 280.53151104430776
    kd: 31.223554217708212
    ki: 20.0
