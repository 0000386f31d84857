# Real-time runs on a shared or virtual machine: the default 3-period watchdogs (docs/model.md
# §7) trip on the first scheduling stall longer than 3 ms, which such hosts have
# (p99 wake-up lateness up to 13 ms). 50 periods = 50 ms at Ts = 1 ms.
#   fjr-hil --case 1 --mode realtime --config configs/bus/tolerant.yaml
bus:
  watchdog_periods: 50
