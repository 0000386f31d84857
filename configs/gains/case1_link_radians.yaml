# The case-1 gains read as a link-angle PID scaled into rotor radians (x 1/r = x 100):
# theta_md = (20 E + 2 dE/dt + 10 int E) / r. Used in the README to show that this other
# reading of the outer loop does not reproduce the paper's case 1 either.
controller:
  gains: {kp: 2000.0, kd: 200.0, ki: 1000.0}
