# Case 1 (docs/model.md §6): nominal plant, kp = 20, ki = 10, kd = 2 (Figs. 4-6).
case: {number: 1, title: "Nominal plant, hand-set gains"}
controller:
  gains: {kp: 20.0, kd: 2.0, ki: 10.0}
