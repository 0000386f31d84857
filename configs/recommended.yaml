# Recommended deployable configuration (ours, beyond the paper; README "Deployable
# configuration"). A complete overlay for the nominal robot:
#   fjr-sim --case 2 --config configs/recommended.yaml
#   fjr-controller ... --config configs/recommended.yaml   (and fjr-emulator, fjr-hil)
# Controller afc_ff: the paper's adaptive fuzzy inner loop with the outer PID in link units,
# the reference (and the nominal static spring deflection g(theta_d)/K) fed forward through
# the nominal gear, low-pass filtered dE/dt and de/dt, sigma-modification and projection of
# Theta onto a box, conditional-integration anti-windup. Chosen by exploration (random and
# local search, then the neighbourhood checks of `python -m fjr_rt.deploy`); the values are
# the rounded centre of a region where +-5 % on every gain changes CF by < 11 %.
# Check: python -m fjr_rt.deploy configs/recommended.yaml
controller:
  kind: afc_ff
  ts: 0.001
  gains: {kp: 0.7, kd: 0.3, ki: 0.8}   # link rad per link rad (, s, 1/s); divided by r
  gamma1: 16.0
  kb_nominal: 0.26
  sigma: 0.5
  u_max: 40.0
  derivative_cutoff_hz: 200.0        # low-pass on dE/dt
  inner_derivative_cutoff_hz: 0.5    # low-pass on de/dt (the fuzzy input)
  gear_nominal: 0.01
  leakage: 0.15                      # sigma-modification, 1/s
  theta_box: 25.0                    # |Theta_l| <= 25 V
  slew_rate: 0.0                     # no slew limit needed
  anti_windup: true
  gravity_feedforward: true
simulation:
  command_delay: 0
