"""fjr-controller's node: the controller of docs/model.md §3 at a fixed period on the bus.

Lock-step (deterministic): per cycle k the controller takes the feedback of x(t_k),
computes u_k, sends CMD(seq k) and SYNC(k+1); the emulator integrates exactly one
period with u_k and answers with the feedback of x(t_{k+1}) (FB_DRIVE echoing seq k).
SYNC(0) asks for x(t_0) without integrating.

Real-time: cycles on absolute deadlines, moved once (after ALIGN_AFTER cycles) so that the
feedback arrives half a period before each; each uses the newest valid feedback.

Safety: no fresh valid feedback for ``watchdog_periods`` periods (real-time) or within
``lockstep_timeout`` (lock-step) -> zero commands and FAULT; no peer within
``startup_timeout`` -> FAULT; a foreign sender of the controller's own IDs -> logged, counted,
an event (FAULT with ``bus.on_foreign_sender: fault``); SIGINT/SIGTERM/SIGHUP -> zero voltage,
flush, exit 0.

Session binding: the controller claims the emulator's session nonce in its heartbeat and
runs only once the emulator's heartbeat confirms it is bound to this controller; then only
frames protected for the pair's session are believed. An emulator bound to another
controller for longer than ``session_timeout`` (plus two heartbeats) makes this one refuse:
FAULT ``drive_owned``, "another controller owns this drive", nothing sent to the drive.
An emulator heartbeat with another nonce is logged, not believed; if the feedback then
stops, the watchdog FAULT is reported as ``peer_restarted`` (never resumed silently).
"""

from __future__ import annotations

import math
import time

import numpy as np

from plant_emulator.sensors import command_on_bus, quantization_table

from ..config import Config
from ..controller import (
    D_SMALL_DE, D_SMALL_E, D_THETA_MD, N_DIAG, controller_step_inplace, initial_state, theta_norm,
    trajectory,
)
from ..kinds import kind_code
from ..metrics import summarize
from ..protocol import (
    CMD, EMCY_CONTROLLER, EMCY_EMULATOR, FB_DRIVE, FB_ENC1, FB_ENC2, HEARTBEAT_CONTROLLER,
    HEARTBEAT_EMULATOR, NO_SEQ, SEQ_MOD, SYNC, EMCY_REASONS,
)
from ..sim import n_steps, pack_controller
from .node import EXIT_FAULT, EXIT_OK, MODE_CODES, BusDown, BusNode, PeerTracker
from .options import RuntimeOptions, bus_guard_options
from .recorder import RunRecorder
from .timing import Deadlines, now, phase_shift

TRACE_COLUMNS = (
    "cycle", "t", "wall", "theta_d1", "theta_d2", "theta1", "theta2", "theta_m1", "theta_m2",
    "ia1", "ia2", "u1", "u2", "E1", "E2", "e1", "e2", "de1", "de2", "theta_md1", "theta_md2",
    "Theta_norm1", "Theta_norm2", "fb_age", "late_us", "compute_us",
)


#: the real-time grid is aligned to the feedback's arrival phase once, after this many
#: cycles, from the arrivals of the last ALIGN_CYCLES of them (the first ones are cold)
ALIGN_AFTER = 25
ALIGN_CYCLES = 20


def command_values(seq: int, reenable: bool, u_bus: np.ndarray) -> tuple:
    """The CMD frame's signals in the DBC's order for command ``seq``: the bus voltages with
    the drives enabled, or, for a drive re-enable, one disabled command at 0 V."""
    if reenable:
        return 0.0, 0.0, 0, 0, seq
    u1, u2 = u_bus.tolist()
    return u1, u2, 1, 1, seq


class ControllerNode(BusNode):
    role = "controller"

    def __init__(self, bus, recorder: RunRecorder, cfg: Config, opts: RuntimeOptions, mode: str,
                 duration: float | None = None) -> None:
        super().__init__(bus, recorder, [FB_ENC1, FB_ENC2, FB_DRIVE, HEARTBEAT_EMULATOR, EMCY_EMULATOR],
                         HEARTBEAT_CONTROLLER, EMCY_CONTROLLER, mode, opts.heartbeat_period,
                         opts.max_delta_counter, **bus_guard_options(cfg, opts, mode))
        self.signal_order(CMD, ("u1", "u2", "enable1", "enable2", "cmd_seq"))  # _send_command's order
        self.cfg = cfg
        self.opts = opts
        self.ts = cfg.controller.ts
        self.steps = n_steps(cfg) if duration is None else int(round(duration / self.ts))
        self.kind = kind_code(cfg.controller.kind)
        self.cp = pack_controller(cfg)
        self.q = quantization_table()
        self.quant = cfg.simulation.quantize
        self.amp = cfg.simulation.trajectory.amplitude
        self.half_period = cfg.simulation.trajectory.half_period
        self.st = initial_state()
        self.u = np.zeros(2)
        self.u_bus = np.zeros(2)
        self.diag = np.zeros((2, N_DIAG))
        self.theta = np.zeros(2)
        self.theta_m = np.zeros(2)
        self.ia = np.zeros(2)
        self.theta_d = np.zeros(2)
        self.peer = PeerTracker()
        # newest feedback: values and arrival (monotonic s); a set is complete on FB_DRIVE
        self._enc: dict[str, tuple[float, float] | None] = {FB_ENC1: None, FB_ENC2: None}
        self.fb_time = -math.inf  # arrival of the newest complete feedback set
        self.fb_echo = -1
        self.fb_sets = 0
        self.fb_arrival = -math.inf  # kernel arrival time of the newest complete set (monotonic s)
        self.drive_fault = False
        self._cmd_sent_at = np.full(SEQ_MOD, np.nan)
        self.errors = np.full((self.steps + 1, 2), np.nan)
        self.commands = np.full((self.steps + 1, 2), np.nan)
        self.cycles_done = 0
        self.reenable_pending = False
        self._next_reenable = 0  # first cycle a drive re-enable may be tried again
        self._sync_time = -math.inf
        # real time: the next cycle's step computed ahead, when its feedback set completed
        self._next_k: int | None = None  # the next cycle's index while operational (prepare_ahead)
        self._deadline = math.inf  # its deadline (monotonic s)
        self._prepared: tuple | None = None
        self._st_next = initial_state()
        self._u_next = np.zeros(2)
        self._u_bus_next = np.zeros(2)
        self._diag_next = np.zeros((2, N_DIAG))
        self._theta_d_next = np.zeros(2)
        ix = self.index
        self._i_enc = (ix[FB_ENC1]["theta1"], ix[FB_ENC1]["theta_m1"], ix[FB_ENC2]["theta2"], ix[FB_ENC2]["theta_m2"])
        d = ix[FB_DRIVE]
        self._i_drive = (d["ia1"], d["ia2"], d["fault1"], d["fault2"], d["cmd_seq_echo"])
        h = ix[HEARTBEAT_EMULATOR]
        self._i_hb = (h["session_nonce"], h["state"], h["mode"], h["peer_valid"], h["peer_nonce_lo"])
        self.owned_since: float | None = None  # emulator seen bound to another controller
        self.owner: int | None = None
        self.restart_suspect: int | None = None  # another emulator nonce seen while bound
        self.lost_suspect: int | None = None  # the bound emulator said it released us
        self._hb_id = self.proto.frame_id(HEARTBEAT_EMULATOR)
        self._hb_decode = self.proto.codecs[HEARTBEAT_EMULATOR].decode
        e = ix[EMCY_EMULATOR]
        self._i_emcy = (e["reason"], e["detail"])
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from cache) every kernel the cycle calls, before the first deadline."""
        st = initial_state()
        controller_step_inplace(self.kind, st, self.theta, self.theta_m, self.ia, self.theta_d,
                                self.cp, self.u, self.diag)
        command_on_bus(self.u, self.q, self.quant, self.u_bus)
        theta_norm(st, 0)
        trajectory(0.0, 1.0, 1.0)
        self.u[:] = 0.0
        self.u_bus[:] = 0.0

    # -- frames --------------------------------------------------------------------
    def handle(self, name: str | None, values: tuple | None, t: float) -> None:
        if name is None or values is None:
            return
        if name == FB_DRIVE:
            i1, i2, f1, f2, ie = self._i_drive
            e1, e2 = self._enc[FB_ENC1], self._enc[FB_ENC2]
            if e1 is None or e2 is None:
                return  # incomplete set (start-up or a lost encoder frame): wait for the next
            self.theta[0], self.theta_m[0] = e1
            self.theta[1], self.theta_m[1] = e2
            self.ia[0], self.ia[1] = values[i1], values[i2]
            self.fb_echo = values[ie]
            self.fb_time = t
            self.fb_arrival = min(t, self.arrival)
            self.fb_sets += 1
            self._enc[FB_ENC1] = self._enc[FB_ENC2] = None
            fault = bool(values[f1] or values[f2])
            if fault and not self.drive_fault and self.state == "operational":
                self.rec.event("drive_fault", echo=self.fb_echo)
            self.drive_fault = fault
            sent = self._cmd_sent_at[self.fb_echo] if self.fb_echo != NO_SEQ else math.nan
            if sent == sent:
                self.stats.rtt.append(self.fb_arrival - sent)  # to the frame's arrival
                self._cmd_sent_at[self.fb_echo] = math.nan
            if self._next_k is not None and now() < self._deadline:
                self._prepare_control(self._next_k)
        elif name == FB_ENC1 or name == FB_ENC2:
            a, b, c, d = self._i_enc
            self._enc[name] = (values[a], values[b]) if name == FB_ENC1 else (values[c], values[d])
        elif name == HEARTBEAT_EMULATOR:
            self._on_heartbeat(values, t)
        elif name == EMCY_EMULATOR:
            ir, idt = self._i_emcy
            self.rec.event("peer_emergency", reason=EMCY_REASONS.get(values[ir], values[ir]),
                           detail=values[idt])

    def foreign_sender_fault(self, msg) -> None:
        self.fault("foreign_sender", detail=msg.arbitration_id,
                   why=f"frame {msg.arbitration_id:#05x} with one of the controller's IDs from another sender")

    def _on_heartbeat(self, values: tuple, t: float) -> None:
        i_nonce, i_state, i_mode, i_valid, i_peer = self._i_hb
        nonce, valid, peer_lo = values[i_nonce], values[i_valid], values[i_peer]
        mine = bool(valid) and peer_lo == self.nonce & 0xFFF
        if self.session is None:
            if mine:
                self.peer.update(nonce, values[i_state], values[i_mode], t)
                self.bind_session(self.nonce, nonce)
                self.hb_peer = nonce
                self.owned_since = None
            elif valid:  # bound to another controller
                if self.owned_since is None:
                    self.owned_since = t
                    self.owner = peer_lo
                    self.rec.event("drive_owned", emulator=f"{nonce:08x}", owner_lo=f"{peer_lo:03x}",
                                   why="another controller owns this drive")
                self.hb_peer = nonce  # keep claiming: it is ours if the owner goes away
            else:  # an unbound emulator: claim it (the emulator binds, then confirms)
                self.owned_since = None
                if self.hb_peer != nonce:
                    self.hb_peer = nonce
                    self.heartbeat(now(), force=True)
            return
        if nonce != self.session[1]:
            # a restarted emulator or a spoofed heartbeat: not believed; if the feedback of
            # the bound session stops, the watchdog fault says peer_restarted
            self.restart_suspect = nonce
            self.note_foreign("foreign_emulator", nonce, why="emulator heartbeat of another session")
            return
        self.peer.update(nonce, values[i_state], values[i_mode], t)
        if not mine:
            # not believed on its own (a copied nonce would be a one-frame denial of service):
            # a really released session's feedback stops, and the watchdog says session_lost
            if self.lost_suspect is None:
                self.rec.event("session_release_seen", emulator=f"{nonce:08x}")
            self.lost_suspect = nonce
        elif values[i_mode] not in (0, MODE_CODES[self.mode]):
            self.fault("invalid_data", detail=values[i_mode], why="peer runs another timing mode")

    def on_out_of_sequence(self, msg) -> None:
        """A restarted emulator's first heartbeat is usually out of sequence (its counters
        start again at 0) and is rejected: note its nonce all the same (logged, not believed)."""
        if msg.arbitration_id != self._hb_id or self.session is None:
            return
        err, _counter, values = self._hb_decode(bytes(msg.data[:8]))
        i_nonce = self._i_hb[0]
        if not err and values is not None and values[i_nonce] != self.session[1]:
            self.restart_suspect = values[i_nonce]
            self.note_foreign("foreign_emulator", values[i_nonce], why="emulator heartbeat of another session")

    def feedback_fault(self, k: int, why: str) -> None:
        """The feedback watchdog: peer_restarted when another emulator session was seen."""
        if self.restart_suspect is not None:
            self.fault("peer_restarted", detail=self.restart_suspect, why=why)
        elif self.lost_suspect is not None:
            self.fault("session_lost", detail=self.lost_suspect, why=why)
        else:
            self.fault("feedback_timeout", detail=k, why=why)

    # -- control -------------------------------------------------------------------
    def _prepare_control(self, k: int) -> None:
        """Cycle k's controller step and command frame, computed now that its feedback set is
        complete (before the deadline), into spare arrays. The cycle at the deadline takes them
        only if its inputs are still the same then (cycle k, this feedback set, no drive
        re-enable pending); else it computes the step itself. Same functions, same inputs:
        the same state, command and frame, bit for bit, as the cycle would compute."""
        t0 = time.perf_counter()
        self._st_next[:] = self.st
        self._law(k, self._st_next, self._theta_d_next, self._u_next, self._diag_next)
        command_on_bus(self._u_next, self.q, self.quant, self._u_bus_next)
        frame = None
        if k < self.steps:
            frame = self.prepare_values(CMD, *command_values(k % SEQ_MOD, self.reenable_pending, self._u_bus_next))
        self._prepared = (self._cycle_inputs(k), frame, time.perf_counter() - t0)

    def _law(self, k: int, st: np.ndarray, theta_d: np.ndarray, u: np.ndarray, diag: np.ndarray) -> None:
        """Cycle k's trajectory point into ``theta_d`` and the control law on the newest
        feedback: ``st`` advanced in place, the voltage into ``u``, diagnostics into ``diag``."""
        t = k * self.ts
        theta_d[0] = trajectory(t, self.amp[0], self.half_period)
        theta_d[1] = trajectory(t, self.amp[1], self.half_period)
        controller_step_inplace(self.kind, st, self.theta, self.theta_m, self.ia, theta_d, self.cp, u, diag)

    def _cycle_inputs(self, k: int) -> tuple[int, int, bool]:
        """What cycle k's step and command depend on, besides the controller state (which only
        a step changes): the cycle, the feedback set, a pending drive re-enable."""
        return k, self.fb_sets, self.reenable_pending

    def control(self, k: int, late: float, fb_age: float) -> None:
        """Cycle k: controller step on the newest feedback, command on the bus, trace row."""
        t0 = self.cycle_begin()
        prepared, self._prepared = self._prepared, None
        frame = None
        ahead = prepared is not None and prepared[0] == self._cycle_inputs(k)
        if ahead:
            _key, frame, self.ahead_time = prepared  # type: ignore[misc]  # computed when the feedback set completed
            self.theta_d[:] = self._theta_d_next
            self.st[:] = self._st_next
            self.u[:] = self._u_next
            self.diag[:] = self._diag_next
        else:
            self._law(k, self.st, self.theta_d, self.u, self.diag)
        if not (math.isfinite(self.u[0]) and math.isfinite(self.u[1])
                and math.isfinite(self.diag[0, D_THETA_MD]) and math.isfinite(self.diag[1, D_THETA_MD])):
            # the offline loop's divergence rule: never a NaN (or a silent 0 V) on the bus
            self.fault("envelope_exceeded", detail=k, why=f"non-finite controller output at cycle {k}")
            return
        if ahead:
            self.u_bus[:] = self._u_bus_next
        else:
            command_on_bus(self.u, self.q, self.quant, self.u_bus)
        if k < self.steps:
            self._send_command(k, frame)
        compute = self.cycle_end(late, t0)
        st = self.st
        n1 = theta_norm(st, 0)
        n2 = theta_norm(st, 1)
        dg = self.diag
        E1, E2 = self.theta_d[0] - self.theta[0], self.theta_d[1] - self.theta[1]
        self.errors[k] = (E1, E2)
        self.commands[k] = self.u_bus
        self.rec.row((k, k * self.ts, time.time(), self.theta_d[0], self.theta_d[1], self.theta[0], self.theta[1],
                      self.theta_m[0], self.theta_m[1], self.ia[0], self.ia[1], self.u_bus[0], self.u_bus[1],
                      E1, E2, dg[0, D_SMALL_E], dg[1, D_SMALL_E], dg[0, D_SMALL_DE], dg[1, D_SMALL_DE],
                      dg[0, D_THETA_MD], dg[1, D_THETA_MD], n1, n2,
                      fb_age, late * 1e6, compute * 1e6))
        self.cycles_done += 1

    def _send_command(self, k: int, frame=None) -> None:
        """Cycle k's command (``frame``: as prepared ahead, sent unless stale)."""
        seq = k % SEQ_MOD
        reenable, self.reenable_pending = self.reenable_pending, False
        self._cmd_sent_at[seq] = now()
        if frame is not None and self.send_prepared((frame,)) is not None:
            return
        self.send_values(CMD, *command_values(seq, reenable, self.u_bus))

    def safe_stop_commands(self, repeats: int = 3) -> None:
        """Zero voltage with the drives disabled, sent a few times (lossy bus)."""
        for _ in range(repeats):
            self.send(CMD, u1=0.0, u2=0.0, enable1=0, enable2=0, cmd_seq=NO_SEQ)

    def fault(self, reason: str, detail: int = 0, **info) -> None:
        if self.state == "fault":
            return
        self.fault_reason = reason
        self.fault_why = info.get("why")
        self.set_state("fault", reason=reason, detail=detail, **info)
        if reason == "drive_owned":  # not ours: send the drive nothing at all
            self.hb_peer = None
            self.heartbeat(now(), force=True)
            return
        self.safe_stop_commands()
        self.emergency(reason, detail)
        self.heartbeat(now(), force=True)

    # -- start-up ------------------------------------------------------------------
    def wait_for_peer(self, deadline: float) -> bool:
        """PRE_OPERATIONAL: heartbeats out, until the emulator's heartbeat arrives."""
        self.set_state("pre_operational")
        owner_wait = self.opts.session_timeout + 2 * self.opts.heartbeat_period
        while self.session is None and self.state != "fault":
            if self.stop_requested:
                return False
            t = now()
            if self.owned_since is not None and t - self.owned_since > owner_wait:
                self.fault("drive_owned", detail=self.owner or 0,
                           why="another controller owns this drive")
                return False
            if t > deadline:
                self.fault("startup_timeout",
                           why=("no emulator heartbeat" if self.hb_peer is None
                                else "the emulator did not bind to this controller")
                           + f" within bus.startup_timeout = {self.opts.startup_timeout:g} s")
                return False
            self.heartbeat(t)
            self.pump(min(t + 0.02, deadline))
        return self.state != "fault"

    # -- runs ----------------------------------------------------------------------
    def run(self) -> int:
        self.rec.event("start", role=self.role, mode=self.mode, steps=self.steps, ts=self.ts,
                       nonce=f"{self.nonce:08x}", controller=self.cfg.controller.kind)
        self.discard_backlog()
        try:
            if self.mode == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        except BusDown as exc:
            self.fault("bus_error", why=str(exc))
        except Exception as exc:  # noqa: BLE001 - record, fail safe, report in one line
            self.rec.event("internal_error", error=repr(exc))
            try:
                self.fault("internal_error", why=repr(exc))
            except Exception:  # noqa: BLE001
                pass
            self.finish()
            raise
        return self.finish()

    def _await_feedback(self, echo: int, deadline: float) -> bool:
        """Lock-step: handle frames until the feedback set echoing ``echo`` arrives."""
        while self.fb_echo != echo or self.fb_time < self._sync_time:
            t = now()
            if self.stop_requested or self.state == "fault":
                return False
            if t > deadline:
                return False
            # at most 50 ms per receive: a SIGINT/SIGTERM is acted on promptly
            name, values, ta = self.poll(min(deadline - t, 0.05))
            if name is not None:
                self.handle(name, values, ta)
            self.heartbeat(now())
        return True

    def _run_lockstep(self) -> None:
        self.stats.paced = False
        start_deadline = now() + self.opts.startup_timeout
        if not self.wait_for_peer(start_deadline):
            return
        # SYNC(0): report x(t0); retried until the start-up deadline (peer may still be joining)
        while True:
            self._sync_time = now()
            self.send(SYNC, cycle=0)
            if self._await_feedback(NO_SEQ, min(now() + self.opts.lockstep_timeout, start_deadline)):
                break
            if self.stop_requested or self.state == "fault":
                return
            if now() > start_deadline:
                self.fault("startup_timeout", why="no feedback to SYNC(0)")
                return
        self.set_state("operational")
        for k in range(self.steps + 1):
            self.control(k, 0.0, 0.0)
            self.rec.maybe_flush()
            if k == self.steps or self.stop_requested or self.state == "fault":
                break
            self._sync_time = now()
            self.send(SYNC, cycle=k + 1)
            if not self._await_feedback(k % SEQ_MOD, now() + self.opts.lockstep_timeout):
                if self.stop_requested or self.state == "fault":
                    break
                self.feedback_fault(k, f"no lock-step reply for cycle {k + 1}")
                break

    def _run_realtime(self) -> None:
        start_deadline = now() + self.opts.startup_timeout
        if not self.wait_for_peer(start_deadline):
            return
        self._sync_time = -math.inf
        while self.fb_sets == 0:  # first complete feedback set
            if self.stop_requested or self.state == "fault":
                return
            t = now()
            if t > start_deadline:
                self.fault("startup_timeout", why="no feedback")
                return
            self.heartbeat(t)
            self.pump(min(t + 0.01, start_deadline))
        self.set_state("operational")
        watchdog = self.opts.watchdog_periods * self.ts
        grid = Deadlines(self.ts, now())
        offsets: list[float] = []  # feedback arrival - deadline, s (the phase alignment)
        fb_seen = self.fb_sets
        k = 0
        while k <= self.steps:
            if self.opts.prepare_ahead:
                self._next_k, self._deadline = k, grid.deadline
            self.pump(grid.deadline)  # sleep in recv until the deadline, handling frames
            t_wake = now()
            late = t_wake - grid.deadline
            if self.stop_requested or self.state == "fault":
                break
            fb_age = t_wake - self.fb_time
            if fb_age > watchdog:
                self.feedback_fault(k, f"no fresh valid feedback for {fb_age * 1e3:.1f} ms at cycle {k}")
                break
            if self.drive_fault:
                if self.opts.on_drive_fault == "fault":
                    self.fault("invalid_data", detail=k, why="drive reports a fault (emulator watchdog)")
                    break
                # explicit re-enable: one disabled command, then enabled ones; the feedback
                # shows the fault for a round trip more, so do not disarm it again at once
                if k >= self._next_reenable:
                    self.reenable_pending = True
                    self._next_reenable = k + 20
                    self.rec.event("drive_reenable", cycle=k)
            self.control(k, late, fb_age)
            self.heartbeat(t_wake)
            self.rec.maybe_flush()
            if k < ALIGN_AFTER and self.fb_sets != fb_seen and k >= ALIGN_AFTER - ALIGN_CYCLES:
                offsets.append(self.fb_arrival - grid.deadline)
            fb_seen = self.fb_sets
            # cycles skipped to keep the phase (those past the last cycle are not cycles of
            # the run: recorded + skipped = steps + 1 after a complete run)
            skipped = min(grid.advance(now()), self.steps - k)
            if skipped:
                self.stats.overruns += 1
                self.stats.skipped += skipped
                self.rec.event("overrun", cycle=k, skipped=skipped)
            if k < ALIGN_AFTER <= k + 1 + skipped:
                self._align(grid, offsets, k)
            k += 1 + skipped
        self._next_k = None
        self._prepared = None

    def _align(self, grid: Deadlines, offsets: list[float], k: int) -> None:
        """Move the deadlines once so that the feedback arrives half a period before each.

        The emulator steps on its own grid; where its feedback happened to arrive just before
        the controller's deadlines, every cycle began by handling the frames of the set
        (period error p50 72 us against 23 us here, in runs of either phase). From the arrival
        phase of the sets of ALIGN_CYCLES cycles, the next deadline moves later by less than a
        period, once: that one period is longer, as after a late cycle; then feedback within
        +-ts/2 of its phase meets no deadline."""
        if len(offsets) < ALIGN_CYCLES // 2:  # a lossy start: keep the grid, say so
            self.rec.event("phase", cycle=k, feedback_sets=len(offsets), shift_us=0.0)
            return
        shift = phase_shift(offsets, self.ts, 0.5 * self.ts)
        grid.deadline += shift
        self.rec.event("phase", cycle=k, feedback_sets=len(offsets), shift_us=round(shift * 1e6, 1),
                       feedback_before_deadline_us=round(0.5 * self.ts * 1e6, 1))

    # -- end -----------------------------------------------------------------------
    def finish(self) -> int:
        if self.state != "fault":
            self.set_state("stopping", signal=self.stop_requested)
            self.safe_stop_commands()
            self.heartbeat(now(), force=True)
            self.set_state("stopped")  # the last state on the bus was stopping; the run is over
        n = self.cycles_done
        summary = self.base_summary()
        summary.update({"steps": self.steps, "cycles_recorded": n, "ts": self.ts,
                        "feedback_sets": self.fb_sets,
                        "controller": self.cfg.controller.kind})
        ok = np.isfinite(self.errors[:, 0])
        if ok.any():
            t = np.arange(self.steps + 1)[ok] * self.ts
            err = self.errors[ok]
            cost = float(np.sum(err[:-1] ** 2) * self.ts / max(t[-1] - t[0], self.ts)) if len(t) > 1 else math.nan
            summary["metrics"] = summarize(t, err, self.commands[ok], cost, self.cfg.controller.u_max,
                                           False).as_dict()  # a FAULT is reported as the state
        self.rec.write_summary(summary)
        self.rec.event("stop", state=self.state, reason=self.fault_reason, cycles=n)
        self.rec.close()
        return EXIT_FAULT if self.state == "fault" else EXIT_OK
