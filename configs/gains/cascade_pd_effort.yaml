# cascade_pd (cascade_pd) tuned by `fjr-compare --tune`: PSO 20 particles x 100 iterations (nfev 2020), seed 1,
# cost effort (w_u2=0.0001, w_du=0.01) on the nominal plant, 20 s reference.
# Result: cost 0.120534; CF 0.0851328, max|E| 0.3191 / 0.2900 rad, saturated 4.9 %, mean|du| 0.611 V/period.
# Use: fjr-sim --case 2 --gains configs/gains/cascade_pd_effort.yaml
controller:
  kind: cascade_pd
  gains:
    kp: 311.30978366619684
    kd: 46.42212340570318
    ki: 19.996956133182756
  inner_kp: 12.644619743747347
  inner_kd: 1.0914340427000518e-05
