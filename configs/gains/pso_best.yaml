# Best gains found by fjr-tune (PSO, trial 3, trial seed 12697330072698581940, study seed 1).
# CF = 0.09491287058455003 over 20 s on the nominal plant (case 2 configuration).
# Made by: fjr-tune --algo both --trials 20 --seed 1 --out runs/tune
# Use: fjr-sim --case 2 --gains <this file>
controller:
  gains: {kp: 282.3355709206912, kd: 31.216792366686448, ki: 20.0}
