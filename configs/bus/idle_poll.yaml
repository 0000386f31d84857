# Real-time runs where a halted CPU wakes slowly (virtual machines): keep every CPU the node
# may run on busy with a SCHED_IDLE loop, so that no CPU halts between cycles (the
# user-space twin of the kernel's idle=poll; fjr_rt/runtime/idle.py). Costs 100 % CPU.
# Stack it on another overlay:
#   fjr-hil --case 1 --mode realtime --config configs/bus/tolerant.yaml --config configs/bus/idle_poll.yaml
bus:
  idle_poll: true
