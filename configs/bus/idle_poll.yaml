# Real-time runs where a halted CPU wakes slowly (virtual machines): keep every CPU the node
# may run on busy with a SCHED_IDLE loop, so that no CPU halts between cycles (the
# user-space twin of the kernel's idle=poll; fjr_rt/runtime/idle.py). Costs 100 % CPU.
# Only for a host without a cpuidle driver: where one runs (/sys/devices/system/cpu/cpuidle/
# current_driver, e.g. haltpoll), the nodes' /dev/cpu_dma_latency request already keeps the
# CPUs polling in the kernel, and the pollers only slow the pair (docs/performance.md).
# Stack it on another overlay:
#   fjr-hil --case 1 --mode realtime --config configs/bus/tolerant.yaml --config configs/bus/idle_poll.yaml
bus:
  idle_poll: true
