"""Keeping CPUs out of their idle halt during a real-time run.

Between two cycles a real-time process sleeps; a CPU with nothing else to run then halts.
Waking a halted CPU costs its exit latency, and on a virtual machine much more: the halted
vCPU leaves the guest, the host runs something else on that core, and the cycle that wakes
it finds its caches cold. A Python cycle is mostly memory traffic, so it runs 3-10x slower
after a halt than hot (docs/performance.md, "the halted CPU"). Two remedies, both the
standard ones of real-time Linux:

* ``/dev/cpu_dma_latency``: holding it open with 0 written tells the cpuidle governor to
  use no idle state with an exit latency above 0 us (what ``cyclictest`` does by default).
  Effective wherever a cpuidle driver runs (e.g. ``haltpoll`` on a KVM guest: its POLL
  state then replaces the halt, and a CPU polling in the kernel is woken without an
  interrupt); a no-op on a guest without one (the halt is then the architecture's default
  idle).
* idle pollers (``bus.idle_poll``, off by default): one ``SCHED_IDLE`` busy loop per CPU the
  node may run on, which the scheduler runs only when nothing else wants that CPU. The CPU
  never halts (the user-space twin of the kernel's ``idle=poll``); a timer or frame that
  wakes the real-time thread preempts the poller at once. It costs each CPU's idle time:
  100 % load and the power that goes with it, for as long as the node runs. For a host
  without a cpuidle driver only: where the kernel polls (above), a CPU running a poller
  must be sent an interrupt to wake the other node, and the pair ran slower with them
  (docs/performance.md, "Work prepared ahead").
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from collections.abc import Iterable

CPU_DMA_LATENCY = "/dev/cpu_dma_latency"

#: the poller: ignores the terminal's SIGINT (its node stops it), dies with its parent
#: (PR_SET_PDEATHSIG, and a parent check every few ms), runs on one CPU at SCHED_IDLE
_POLLER = r"""
import ctypes, os, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
parent, cpu = int(sys.argv[1]), int(sys.argv[2])
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL
except (OSError, AttributeError):
    pass
os.sched_setaffinity(0, {cpu})
os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
sys.stdout.write("ok\n")
sys.stdout.flush()
getppid = os.getppid
while getppid() == parent:
    for _ in range(20000):
        pass
"""


class CpuDmaLatency:
    """``/dev/cpu_dma_latency`` held at ``us`` microseconds while open (a PM QoS request)."""

    def __init__(self, us: int = 0, path: str = CPU_DMA_LATENCY) -> None:
        self.fd: int | None = None
        try:
            fd = os.open(path, os.O_WRONLY)
        except OSError as exc:
            self.granted = f"not held ({exc.strerror or exc})"
            return
        try:
            os.write(fd, struct.pack("i", us))
        except OSError as exc:
            os.close(fd)
            self.granted = f"not held ({exc.strerror or exc})"
            return
        self.fd = fd
        self.granted = f"{us} us (held)"

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class IdlePollers:
    """One SCHED_IDLE busy-loop process per CPU in ``cpus`` (see the module docstring).

    Start them before the caller asks for SCHED_FIFO: a child inherits its parent's policy
    until it has switched itself to SCHED_IDLE.
    """

    def __init__(self, cpus: Iterable[int]) -> None:
        self.cpus = sorted(set(cpus))
        self.procs: list[subprocess.Popen] = []
        failed: list[str] = []
        for cpu in self.cpus:
            try:
                p = subprocess.Popen([sys.executable, "-S", "-c", _POLLER, str(os.getpid()), str(cpu)],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, close_fds=True)
            except OSError as exc:
                failed.append(f"CPU {cpu}: {exc.strerror or exc}")
                continue
            self.procs.append(p)
        for cpu, p in zip(self.cpus, list(self.procs)):
            line = p.stdout.readline() if p.stdout else b""
            if line.strip() != b"ok":  # it could not pin itself or take SCHED_IDLE
                err = (p.stderr.read() if p.stderr and p.poll() is not None else b"").decode(errors="replace")
                failed.append(f"CPU {cpu}: {err.strip().splitlines()[-1] if err.strip() else 'no answer'}")
                p.kill()
                p.wait()
                self.procs.remove(p)
        n = len(self.procs)
        self.granted = (f"{n} SCHED_IDLE poller{'s' if n != 1 else ''} (CPU "
                        f"{', '.join(str(c) for c in self.cpus if c not in _failed_cpus(failed))})"
                        if n else "none")
        if failed:
            self.granted += f"; refused: {'; '.join(failed)}"

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            p.wait()
            for f in (p.stdout, p.stderr):
                if f is not None:
                    f.close()
        self.procs = []

    def __enter__(self) -> IdlePollers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _failed_cpus(failed: list[str]) -> set[int]:
    return {int(f.split(":")[0].split()[1]) for f in failed}


def node_cpus(cpu: int | None) -> set[int]:
    """The CPUs a node may run on: ``{cpu}`` when pinned, else its affinity set."""
    return {cpu} if cpu is not None else set(os.sched_getaffinity(0))
