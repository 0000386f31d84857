"""fjr-emulator's node: the plant of docs/model.md §1 with its drives and sensors, on the bus.

The plant is :func:`plant_emulator.dynamics.rk4_period` and the sensors are
:func:`plant_emulator.sensors.measure`: the very functions of the offline simulation.

Drive: a command applies only while the drive is enabled. Without a valid command for
``watchdog_periods`` control periods the drive latches a fault and applies 0 V from its
next step until an explicit re-enable: a command with enable = 0 followed by one with
enable = 1, both of the bound session.

Session binding: the emulator binds to the first controller whose heartbeat claims the
emulator's session nonce; from then on only frames protected for that session (CRC seeded
with both nonces) are applied. Another controller's heartbeat is logged
(``foreign_controller``) and changes nothing. Without any frame of the bound session for
``session_timeout`` the session is released (drive latched if it was enabled) and a new
controller may bind; it must re-enable the drive explicitly.

Lock-step: SYNC(c) integrates [t_{c-1}, t_c] with CMD(seq c-1) and publishes x(t_c);
SYNC(0) publishes x(t_0). Real-time: the plant is held at its initial state (and its
feedback published every period) until the first enabled command; from then on it
advances with the wall clock in fixed steps, applying the newest command from the step
after its arrival (zero-order hold), and publishes feedback every control period.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from plant_emulator.dynamics import inside_envelope, rk4_period
from plant_emulator.params import STATE_NAMES, pack_plant
from plant_emulator.sensors import measure, quantization_table

from ..config import Config
from ..protocol import (
    CMD, EMCY_CONTROLLER, EMCY_EMULATOR, FB_DRIVE, FB_ENC1, FB_ENC2, HEARTBEAT_CONTROLLER,
    HEARTBEAT_EMULATOR, NO_SEQ, SEQ_MOD, SYNC,
)
from .node import EXIT_FAULT, EXIT_OK, BusDown, BusNode, PeerTracker
from .options import RuntimeOptions, bus_guard_options
from .recorder import RunRecorder
from .timing import Deadlines, now

#: late_us, compute_us: the real-time cycle that ended the row's period (its wake-up after the
#: deadline, its timed work; µs), as in the controller's trace; NaN where no deadline was kept
#: (lock-step, the periods a late cycle integrated to catch up, the final row)
TRACE_COLUMNS = (("step", "t", "wall") + STATE_NAMES
                 + ("u1", "u2", "enabled", "latched", "cmd_seq", "late_us", "compute_us"))


class EmulatorNode(BusNode):
    role = "emulator"

    def __init__(self, bus, recorder: RunRecorder, cfg: Config, opts: RuntimeOptions, mode: str,
                 duration: float | None = None) -> None:
        super().__init__(bus, recorder, [CMD, SYNC, HEARTBEAT_CONTROLLER, EMCY_CONTROLLER],
                         HEARTBEAT_EMULATOR, EMCY_EMULATOR, mode, opts.heartbeat_period,
                         opts.max_delta_counter, **bus_guard_options(cfg, opts, mode))
        # publish() sends the feedback by position (send_values): in this signal order
        self.signal_order(FB_ENC1, ("theta1", "theta_m1"))
        self.signal_order(FB_ENC2, ("theta2", "theta_m2"))
        self.signal_order(FB_DRIVE, ("ia1", "ia2", "enabled1", "saturating1", "fault1", "enabled2",
                                     "saturating2", "fault2", "cmd_seq_echo"))
        self.cfg = cfg
        self.opts = opts
        self.ts = cfg.controller.ts
        self.substeps = cfg.simulation.substeps
        self.p = pack_plant(cfg.plant)
        self.x = cfg.plant.x0()
        self.u_max = cfg.plant.u_max
        self.q = quantization_table()
        self.quant = cfg.simulation.quantize
        self.duration = duration
        self.peer = PeerTracker()
        # drive
        self.enabled = False
        self.latched = False
        self.disable_seen = False  # a disabled command seen since the latch (re-enable armed)
        self.u_applied = np.zeros(2)
        self.applied_seq = NO_SEQ
        self.latches = 0
        # newest valid command
        self.cmd_u = np.zeros(2)
        self.cmd_enable = False
        self.cmd_seq = NO_SEQ
        self.cmd_time = -math.inf
        self.cmd_fresh = False  # arrived since the last lock-step SYNC
        self.commands = 0
        self.missed = 0  # consecutive periods without a valid command
        self.steps_done = 0
        self.t_sim = 0.0
        self.started = False
        self.announce = True  # say on the console when a controller joins
        self._theta = np.zeros(2)
        # real time: the next step computed ahead, when its command arrived (_prepare_step)
        self._rt: tuple[float, int, int] | None = None  # (h, substeps, per_period) while operational
        self._deadline = math.inf  # the real-time cycle's next deadline (monotonic s)
        self._prepared: tuple | None = None
        self._x_next = np.zeros_like(self.x)
        self._u_next = np.zeros(2)
        self._theta_m = np.zeros(2)
        self._ia = np.zeros(2)
        ix = self.index
        c = ix[CMD]
        self._i_cmd = (c["u1"], c["u2"], c["enable1"], c["enable2"], c["cmd_seq"])
        self._i_sync = ix[SYNC]["cycle"]
        h = ix[HEARTBEAT_CONTROLLER]
        self._i_hb = (h["session_nonce"], h["state"], h["mode"], h["peer_valid"], h["peer_nonce_lo"])
        self._hb_ctl_id = self.proto.frame_id(HEARTBEAT_CONTROLLER)
        self._hb_ctl_decode = self.proto.codecs[HEARTBEAT_CONTROLLER].decode
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from cache) the plant kernels before the first step."""
        x = self.x.copy()
        rk4_period(x, self.u_applied, 0.0, self.ts, self.substeps, self.p)
        inside_envelope(x, self.p)
        measure(x, self.q, self.quant, self._theta, self._theta_m, self._ia)

    # -- drive ---------------------------------------------------------------------
    def latch(self, reason: str, detail: int = 0) -> None:
        """Drive fault: 0 V from the next step until an explicit re-enable."""
        if not self.latched:
            self.latched = True
            self.disable_seen = False
            self.latches += 1
            self.u_applied[:] = 0.0
            self.rec.event("drive_latched", reason=reason, t_sim=self.t_sim, detail=detail)
            self.emergency(reason, detail)

    def _on_command(self, values: tuple, t: float) -> None:
        i1, i2, e1, e2, iseq = self._i_cmd
        enable = bool(values[e1] and values[e2])
        self.cmd_u[0], self.cmd_u[1] = values[i1], values[i2]
        self.cmd_enable = enable
        self.cmd_seq = values[iseq]
        self.cmd_time = min(t, self.arrival)  # the frame's arrival (kernel timestamp)
        self.cmd_fresh = True
        self.commands += 1
        if not enable:
            self.enabled = False
            if self.latched:
                self.disable_seen = True
        elif self.latched:
            if self.disable_seen:
                self.latched = False
                self.enabled = True
                self.missed = 0
                self.rec.event("drive_reenabled", t_sim=self.t_sim)
        else:
            self.enabled = True

    def foreign_sender_fault(self, msg) -> None:
        """``bus.on_foreign_sender: fault``: latch 0 V and end the run in FAULT."""
        self.latch("foreign_sender", msg.arbitration_id)
        if self.state != "fault":
            self.fault_reason = "foreign_sender"
            self.set_state("fault", reason="foreign_sender", id=f"{msg.arbitration_id:#05x}")

    def _on_heartbeat(self, values: tuple, t: float) -> None:
        i_nonce, i_state, i_mode, i_valid, i_peer = self._i_hb
        nonce = values[i_nonce]
        claims_me = bool(values[i_valid]) and values[i_peer] == self.nonce & 0xFFF
        if self.session is None:
            if claims_me:
                self.peer = PeerTracker()
                self.peer.update(nonce, values[i_state], values[i_mode], t)
                self.disable_seen = False  # a re-enable must come wholly from this session
                # (bind_session resets the session frames' counters; the heartbeat's stays, so a
                # duplicate of this very heartbeat is still REPEATED)
                if self.announce:
                    print(f"fjr-emulator: controller {nonce:08x} joined (session bound)",
                          file=sys.stderr, flush=True)
                self.bind_session(nonce, self.nonce)
                self.hb_peer = nonce
                self.heartbeat(now(), force=True)  # confirm at once
            return
        if nonce == self.session[0]:
            self.peer.update(nonce, values[i_state], values[i_mode], t)
        else:
            self.note_foreign("foreign_controller", nonce, claims_this_drive=claims_me,
                              why="another controller owns this drive" if claims_me
                              else "another controller on the bus")

    def on_out_of_sequence(self, msg) -> None:
        """A second controller's heartbeats interleave with the bound one's on the same ID, so
        the counter check rejects many of them: still note who sent them (logged only)."""
        if msg.arbitration_id != self._hb_ctl_id or self.session is None:
            return
        err, _counter, values = self._hb_ctl_decode(bytes(msg.data[:8]))
        if not err and values is not None and values[self._i_hb[0]] != self.session[0]:
            self._on_heartbeat(values, now())

    def check_session(self, t: float) -> None:
        """Release a bound session silent for ``session_timeout`` (its controller is gone)."""
        if self.session is not None and t - self.peer.last_seen > self.opts.session_timeout:
            if self.enabled and not self.latched:
                self.latch("session_lost")
            self.enabled = False
            self.disable_seen = False
            self.release_session(f"no frame of the bound session for {self.opts.session_timeout} s")
            self.hb_peer = None
            self.heartbeat(t, force=True)

    def handle(self, name: str | None, values: tuple | None, t: float) -> None:
        if name is None or values is None:
            return
        if self.session is not None and name != HEARTBEAT_CONTROLLER:
            self.peer.last_seen = t  # any frame of the bound session proves it alive
        if name == CMD:
            self._on_command(values, t)
            if self._rt is not None and now() < self._deadline:
                self._prepare_step()
        elif name == SYNC:
            if self.mode == "lockstep":
                self.lockstep_step(values[self._i_sync])
        elif name == HEARTBEAT_CONTROLLER:
            self._on_heartbeat(values, t)
        elif name == EMCY_CONTROLLER:
            self.rec.event("peer_emergency", values=list(values))

    # -- plant ---------------------------------------------------------------------
    def _voltage_choice(self) -> tuple[float, float, int]:
        """(u1, u2 V, command sequence) for the next step: the command if enabled, else 0 V
        (the applied sequence then unchanged)."""
        if self.latched or not self.enabled:
            return 0.0, 0.0, self.applied_seq
        u1, u2 = self.cmd_u.tolist()
        return u1, u2, self.cmd_seq

    def _choose_voltage(self) -> tuple[float, float]:
        """Apply the voltage of the next step (:meth:`_voltage_choice`); returns it."""
        u1, u2, self.applied_seq = self._voltage_choice()
        self.u_applied[0], self.u_applied[1] = u1, u2
        return u1, u2

    def integrate(self, t0: float, h: float, substeps: int) -> bool:
        rk4_period(self.x, self.u_applied, t0, h, substeps, self.p)
        self.steps_done += 1
        if not inside_envelope(self.x, self.p):
            self._left_envelope(t0 + h)
            return False
        return True

    def _left_envelope(self, t: float) -> None:
        """The plant state left plant.envelope at simulated time ``t``: drive latched, FAULT."""
        self.rec.event("envelope_exceeded", t_sim=t, state=[float(v) for v in self.x])
        self.latch("envelope_exceeded")
        self.set_state("fault", reason="envelope_exceeded")
        self.fault_reason = "envelope_exceeded"
        self.fault_why = f"plant state outside plant.envelope at t = {t:.4g} s"

    def _feedback(self, x: np.ndarray, seq: int) -> tuple[tuple, tuple, tuple]:
        """The feedback frames' signal values (FB_ENC1, FB_ENC2, FB_DRIVE) for plant state ``x``,
        the drive's present flags and ``seq``, the sequence number of the command applied."""
        measure(x, self.q, self.quant, self._theta, self._theta_m, self._ia)
        theta1, theta2 = self._theta.tolist()
        theta_m1, theta_m2 = self._theta_m.tolist()
        ia1, ia2 = self._ia.tolist()
        fault = int(self.latched)
        if self.enabled and not fault:
            u1, u2 = self.cmd_u.tolist()
            drive = (ia1, ia2, 1, int(abs(u1) >= self.u_max), 0, 1, int(abs(u2) >= self.u_max), 0, seq)
        else:
            drive = (ia1, ia2, 0, 0, fault, 0, 0, fault, NO_SEQ)
        return (theta1, theta_m1), (theta2, theta_m2), drive

    def publish(self) -> None:
        enc1, enc2, drive = self._feedback(self.x, self.applied_seq)
        self.send_values(FB_ENC1, *enc1)
        self.send_values(FB_ENC2, *enc2)
        self.send_values(FB_DRIVE, *drive)

    def _prepare_step(self) -> None:
        """The next real-time step, computed now that its command has arrived (before the
        deadline): the state it leads to and, if it publishes, its feedback frames encoded and
        sealed. The cycle at the deadline sends them only if the step's inputs are still the
        same then (the same step, voltage, command sequence and drive state: nothing latched,
        no other command since); else it computes the step itself. Same functions, same
        inputs: the same state and frames, bit for bit, as the cycle would compute."""
        t0 = time.perf_counter()
        h, substeps, per_period = self._rt  # type: ignore[misc]  # set while operational
        u1, u2, seq = self._voltage_choice()  # as the deadline's _choose_voltage will choose
        x, u = self._x_next, self._u_next
        x[:] = self.x
        u[0], u[1] = u1, u2
        rk4_period(x, u, self.t_sim, h, substeps, self.p)
        ok = bool(inside_envelope(x, self.p))
        frames = None
        if ok and (self.steps_done + 1) % per_period == 0:
            enc1, enc2, drive = self._feedback(x, seq)
            frames = (self.prepare_values(FB_ENC1, *enc1), self.prepare_values(FB_ENC2, *enc2),
                      self.prepare_values(FB_DRIVE, *drive))
        self._prepared = (self._step_inputs(u1, u2, seq), ok, frames, time.perf_counter() - t0)

    def _step_inputs(self, u1: float, u2: float, seq: int) -> tuple:
        """What the next step and its feedback depend on, besides the plant state (which only
        a step changes): the step number, the voltage, the command sequence, the drive state."""
        return self.steps_done, u1, u2, seq, self.enabled, self.latched

    def record(self, step: int, t: float, late: float = math.nan, compute: float = math.nan) -> None:
        """One trace row: the state at the end of control period ``step``; ``late`` and
        ``compute`` (s) of the real-time cycle that ended it, when one did."""
        x = self.x
        # raw values only: the recorder's writer thread formats them, off the cycle
        self.rec.row((step, t, time.time(), *x.tolist(), self.u_applied[0], self.u_applied[1],
                      int(self.enabled), int(self.latched), self.applied_seq, late * 1e6, compute * 1e6))

    # -- lock-step -----------------------------------------------------------------
    def lockstep_step(self, cycle: int) -> None:
        t0 = self.cycle_begin()
        if cycle == 0:
            self.applied_seq = NO_SEQ
            self.record(0, self.t_sim)
            self.publish()
            return
        if self.cmd_fresh and self.cmd_seq == (cycle - 1) % SEQ_MOD:
            self.missed = 0
        else:
            self.missed += 1
            if self.missed >= self.opts.watchdog_periods:
                self.latch("command_timeout", cycle)
        self.cmd_fresh = False
        self._choose_voltage()
        if not self.enabled or self.latched:
            self.applied_seq = NO_SEQ
        t = (cycle - 1) * self.ts
        ok = self.integrate(t, self.ts, self.substeps)
        self.t_sim = cycle * self.ts
        self.record(cycle, self.t_sim)
        if ok:
            self.publish()
        self.cycle_end(0.0, t0)

    def _run_lockstep(self) -> None:
        self.stats.paced = False
        self.set_state("operational")
        end = None if self.duration is None else now() + self.duration
        while not self.stop_requested and self.state != "fault":
            t = now()
            if end is not None and t > end:
                break
            self.check_session(t)
            self.heartbeat(t)
            name, values, ta = self.poll(0.05)
            if name is not None:
                self.handle(name, values, ta)
            self.rec.maybe_flush()

    # -- real-time -----------------------------------------------------------------
    def _run_realtime(self) -> None:
        self.set_state("pre_operational")
        ts = self.ts
        h = self.opts.emulator_step or ts
        per_period = max(1, int(round(ts / h)))
        h = ts / per_period
        substeps = max(1, int(round(self.substeps / per_period)))
        watchdog = self.opts.watchdog_periods * ts
        end = None if self.duration is None else now() + self.duration
        grid = Deadlines(ts, now())
        # hold the initial state until the first enabled command
        while not self.stop_requested and self.state != "fault" and not (self.enabled and self.cmd_enable):
            t = now()
            if end is not None and t > end:
                return
            self.check_session(t)
            self.heartbeat(t)
            if self.session is not None:  # unbound feedback could be accepted by nobody
                self.publish()
            self.rec.maybe_flush()
            self.pump(grid.deadline)
            grid.advance(now())
        if self.stop_requested:  # stopped before any controller started the plant
            return
        self.set_state("operational")
        self.rec.event("run_started", t_wall=time.time())
        t_start = now()
        grid = Deadlines(h, t_start)
        step = 0
        if self.opts.prepare_ahead:
            self._rt = (h, substeps, per_period)
        while not self.stop_requested and self.state != "fault":
            self._deadline = grid.deadline
            self.pump(grid.deadline)
            if self.stop_requested:
                break
            t_wake = now()
            if end is not None and t_wake > end:
                break
            late = t_wake - grid.deadline
            t0 = self.cycle_begin()
            step, ok = self._realtime_step(step, h, substeps, per_period, t_wake, watchdog, publish=True,
                                           record=False)
            compute = self.cycle_end(late, t0)
            # after the step's work, as the controller does: its trace row (the state it left),
            # and the 10 Hz heartbeat, no part of the plant's step (timed inside it, every 100th
            # cycle sent a fourth frame: the p99)
            if step % per_period == 0:
                self.record(step // per_period, self.t_sim, late, compute)
                self.check_session(t_wake)
            self.heartbeat(t_wake)
            self.rec.maybe_flush()
            skipped = grid.advance(now())
            if skipped:  # keep simulated time = wall time: integrate the missed steps too
                self.stats.overruns += 1
                self.stats.skipped += skipped
                for _ in range(skipped):
                    # the watchdog holds for the missed steps too, at their nominal wall time
                    # (else a stall right after a command would keep applying it)
                    step, ok = self._realtime_step(step, h, substeps, per_period, t_start + step * h,
                                                   watchdog, publish=False)
                    if not ok:
                        break
        self._rt = None
        self._prepared = None

    def _realtime_step(self, step: int, h: float, substeps: int, per_period: int, t_wall: float,
                       watchdog: float, publish: bool, record: bool = True) -> tuple[int, bool]:
        """One real-time plant step of h s: the command watchdog at wall time ``t_wall``, the
        voltage, the integration; at each control period a trace row (unless ``record`` is
        False: the caller queues it after the timed work) and the feedback (if ``publish`` and
        the plant is inside its envelope). Returns (steps done, inside envelope)."""
        if not self.latched and t_wall - self.cmd_time >= watchdog:
            self.latch("command_timeout", step)
        u1, u2 = self._choose_voltage()
        prepared, self._prepared = self._prepared, None
        frames = None
        if prepared is not None and prepared[0] == self._step_inputs(u1, u2, self.applied_seq):
            _key, ok, frames, self.ahead_time = prepared  # computed when the command arrived
            self.x[:] = self._x_next
            self.steps_done += 1
            if not ok:
                self._left_envelope(self.t_sim + h)
        else:
            ok = self.integrate(self.t_sim, h, substeps)
        step += 1
        self.t_sim = step * h
        if step % per_period == 0:
            if record:
                self.record(step // per_period, self.t_sim)
            if ok and publish and (frames is None or self.send_prepared(frames) is None):
                self.publish()
        return step, ok

    # -- run -----------------------------------------------------------------------
    def run(self) -> int:
        self.rec.event("start", role=self.role, mode=self.mode, ts=self.ts, substeps=self.substeps,
                       nonce=f"{self.nonce:08x}")
        self.discard_backlog()
        self.heartbeat(now(), force=True)
        try:
            if self.mode == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        except BusDown as exc:
            self.fault_reason = "bus_error"
            self.fault_why = str(exc)
            self.set_state("fault", reason="bus_error", why=str(exc))
            self.u_applied[:] = 0.0
        return self.finish()

    def finish(self) -> int:
        # the state the drive is left in: 0 V, disabled; recorded as the trace's last row
        # (same step index and time as the last step: from there on, nothing is applied)
        self.u_applied[:] = 0.0
        self.enabled = False
        self.applied_seq = NO_SEQ
        per_period = max(1, int(round(self.ts / (self.opts.emulator_step or self.ts))))
        step = self.steps_done // per_period if self.mode == "realtime" else round(self.t_sim / self.ts)
        self.record(step, self.t_sim)
        if self.state != "fault":
            self.set_state("stopping", signal=self.stop_requested)
            self.heartbeat(now(), force=True)
            self.set_state("stopped")  # the last state on the bus was stopping; the run is over
        summary = self.base_summary()
        summary.update({"steps": self.steps_done, "t_sim": self.t_sim, "commands": self.commands,
                        "latches": self.latches, "latched": self.latched,
                        "drive_at_stop": {"u": [0.0, 0.0], "enabled": False, "latched": self.latched},
                        "final_state": [float(v) for v in self.x]})
        self.rec.write_summary(summary)
        self.rec.event("stop", state=self.state, steps=self.steps_done)
        self.rec.close()
        return EXIT_FAULT if self.state == "fault" else EXIT_OK
