# Case 2 (docs/model.md §6): nominal plant with the PSO-tuned gains (Fig. 9).
# Defaults to the paper's published gains; pass --gains configs/gains/pso_best.yaml
# (written by fjr-tune) for ours.
case: {number: 2, title: "Nominal plant, the paper's published (PSO) gains"}
controller:
  gains: {kp: 408.89, kd: 246.98, ki: 13.87}
