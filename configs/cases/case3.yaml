# Case 3 (docs/model.md §6): robustness with the case-2 gains. A 4 V periodic pulse on each
# motor voltage (period 2 s, delay 0.7 s, width 30 %), tau_d = [-3 cos 5t, 3 sin 5t] N m,
# and the true plant's motor and link parameters at 80 % (the controller keeps Kb = 0.26).
case: {number: 3, title: "Perturbed plant, disturbances, case-2 gains"}
controller:
  gains: {kp: 408.89, kd: 246.98, ki: 13.87}
plant:
  voltage_pulse: {amplitude: 4.0, period: 2.0, delay: 0.7, width: 0.3}
  tau_d: {cos_amplitude: [-3.0, 0.0], sin_amplitude: [0.0, 3.0], omega: 5.0}
  scale: {R: 0.8, Kb: 0.8, L: 0.8, J: 0.8, B: 0.8, r: 0.8, K: 0.8, Km: 0.8,
          m1: 0.8, m2: 0.8, l1: 0.8, l2: 0.8}
