# The paper's PSO gains, as published (case 2).
controller:
  gains: {kp: 408.89, kd: 246.98, ki: 13.87}
