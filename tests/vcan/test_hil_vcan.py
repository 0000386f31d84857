"""HIL on a real SocketCAN vcan0: fjr-emulator and fjr-controller as separate processes.

Two process pairs only (a process takes 1-2 minutes to start in the emulated guest):

* lock-step, case 1, 0.5 s, with ``candump -L vcan0`` started before and stopped after
  both processes:  the trajectory equals fjr-sim's bit for bit; the capture decodes
  with ``python -m cantools decode fjr_rt/data/fjr.dbc`` and holds exactly the frames
  the processes counted as sent (per message);
* real time (``--no-rt``, generous watchdog): the timing is reported, not asserted;
  then ``ip link set vcan0 down`` mid-run: both processes fail safe, with no
  traceback and an intact record; vcan0 is brought back up afterwards.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from fjr_rt.pair import NodeProcess, Pair, socketcan_bus

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "fjr_rt" / "data" / "fjr.dbc"
IN_GUEST = os.environ.get("FJR_VCAN_GUEST") == "1"
WHERE = "QEMU guest" if IN_GUEST else "host"
CASE = 1
# Real-time period in the emulated guest: neither process keeps 1 ms there (the emulator needs
# ~3 ms of CPU per period alone), so the plant, controlled from stale feedback, can leave its
# envelope within seconds. There a real-time pair runs at 10 ms with 20 RK4 substeps (fjr-sim's
# case 1 at this period tracks as at 1 ms: CF 0.822 vs 0.821 rad^2); on a host at the default 1 ms.
GUEST_TS, GUEST_SUBSTEPS = 0.01, 20
LOCKSTEP_DURATION = 0.5  # s of simulated time
# DBC message name -> 11-bit id (fjr_rt/data/fjr.dbc)
FRAME_IDS = {"SYNC": 0x080, "EMCY_CONTROLLER": 0x081, "EMCY_EMULATOR": 0x082, "FB_ENC1": 0x181,
             "FB_ENC2": 0x182, "FB_DRIVE": 0x183, "CMD": 0x201, "HEARTBEAT_CONTROLLER": 0x701,
             "HEARTBEAT_EMULATOR": 0x702}


# -- processes (started by fjr_rt.pair's harness) -------------------------------------------
@dataclasses.dataclass
class Node:
    """A process started by the harness, in a session of its own (killed with its group)."""

    node: NodeProcess

    def __getattr__(self, name: str):  # role, out, popen, started, t_wall, alive, kill, ...
        return getattr(self.node, name)

    def tail(self, n: int = 3000) -> str:
        if self.alive() and IN_GUEST:
            # where is it? (PYTHONFAULTHANDLER=1: SIGABRT dumps every thread's stack)
            self.popen.send_signal(signal.SIGABRT)
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        events = [(e.get("event"), round(e.get("t", 0) - self.t_wall, 1)) for e in self.events()]
        return (f"--- {self.role} (status {self.popen.poll()}; events, s after the start: {events}) "
                f"output (tail) ---\n{self.stderr()[-n:]}")

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())

    def wait(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"{self.role} did not exit within {timeout:.0f} s\n{self.tail()}", pytrace=False)


def start_node(role: str, base: Path, channel: str, mode: str, configs=(), duration=None) -> Node:
    args = [a for c in configs for a in ("--config", str(c))]
    if duration is not None:
        args += ["--duration", str(duration)]
    pair = Pair(base, socketcan_bus(channel), mode=mode, case=CASE, args=[*args, "--no-rt"],
                env={"PYTHONWARNINGS": None, "PYTHONFAULTHANDLER": "1"}, new_session=True)
    return Node(pair.start(role))


def wait_until(pred, timeout: float, what: str, nodes=(), poll: float = 0.1):
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        for n in nodes:
            if not n.alive():
                v = pred()
                if v:
                    return v
                pytest.fail(f"{n.role} exited with {n.popen.returncode} while waiting for {what}\n"
                            + "\n".join(m.tail() for m in nodes), pytrace=False)
        if time.monotonic() > end:
            pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}\n"
                        + "\n".join(m.tail() for m in nodes), pytrace=False)
        time.sleep(poll)


def overlay(path: Path, **bus) -> Path:
    path.write_text("bus: " + json.dumps(bus) + "\n")  # JSON is YAML
    return path


def guest_period(path: Path) -> list[Path]:
    """The config overlay of the guest's real-time period (both processes); none on a host."""
    if not IN_GUEST:
        return []
    path.write_text(f"controller: {{ts: {GUEST_TS}}}\nsimulation: {{substeps: {GUEST_SUBSTEPS}}}\n")
    return [path]


def no_traceback(node: Node) -> None:
    text = node.stderr()
    assert "Traceback" not in text, f"{node.role} printed a traceback\n{text[-4000:]}"


def trace_rows(node: Node):
    from fjr_rt.hil import read_trace

    text = (node.out / "trace.csv").read_text()
    assert text.endswith("\n"), f"{node.role}: trace.csv ends in a partial line"
    cols, data = read_trace(node.out / "trace.csv")
    assert len(data) == text.count("\n") - 1, f"{node.role}: trace.csv has malformed rows"
    return cols, data


def offline_trace(duration: float):
    from fjr_rt.config import load_config
    from fjr_rt.sim import simulate

    cfg = load_config(case=CASE)
    cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=duration))
    return simulate(cfg)


# -- lock-step pair with candump -----------------------------------------------------------
@pytest.fixture(scope="module")
def lockstep_run(vcan_channel, candump_module, tmp_path_factory, guest_timeout, time_scale):
    """candump, then both processes side by side; the controller runs 0.5 s; SIGTERM to the
    emulator; candump stopped last. ``python -m cantools decode`` is started at once (its
    imports overlap the processes' start-up) and fed the capture at the end."""
    base = tmp_path_factory.mktemp("lockstep")
    t0 = time.monotonic()
    # a stalled process in the loaded guest must not trip the lock-step timeout: this run
    # is about the trajectory and the frames
    cfg = overlay(base / "bus.yaml", startup_timeout=guest_timeout(10), lockstep_timeout=guest_timeout(1),
                  session_timeout=guest_timeout(10))
    cap = candump_module(extra_args=("-d", "-r", str(1 << 22)))  # drop monitor, 4 MiB rx buffer
    cap.__enter__()
    decoder = subprocess.Popen([sys.executable, "-m", "cantools", "decode", "-s", str(DBC)], cwd=REPO,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    nodes = []
    try:
        emu = start_node("emulator", base, vcan_channel, "lockstep", [cfg])
        ctl = start_node("controller", base, vcan_channel, "lockstep", [cfg], duration=LOCKSTEP_DURATION)
        nodes = [emu, ctl]
        t_off = time.monotonic()
        offline = offline_trace(LOCKSTEP_DURATION)  # meanwhile, in this process
        t_off = time.monotonic() - t_off
        ctl_status = ctl.wait(timeout=guest_timeout(15))
        t_ctl = time.monotonic()
        emu.popen.send_signal(signal.SIGTERM)
        emu_status = emu.wait(timeout=guest_timeout(2))
        t_emu = time.monotonic()
        cap.stop()
        try:
            dec_out, dec_err = decoder.communicate("\n".join(cap.lines) + "\n", timeout=guest_timeout(8))
        except subprocess.TimeoutExpired:
            os.killpg(decoder.pid, signal.SIGKILL)
            pytest.fail("cantools decode did not finish", pytrace=False)
        t_dec = time.monotonic()
    finally:
        for n in nodes:
            n.kill()
        if decoder.poll() is None:
            os.killpg(decoder.pid, signal.SIGKILL)
            decoder.wait()
        cap.stop()
    ctl_events = ctl.events()
    t_start = [e["t"] for e in ctl_events if e["event"] == "state" and e.get("new") == "operational"]
    t_stop = [e["t"] for e in ctl_events if e["event"] == "stop"]
    run_s = (t_stop[0] - t_start[0]) if t_start and t_stop else float("nan")
    yield dict(base=base, ctl=ctl, emu=emu, ctl_status=ctl_status, emu_status=emu_status,
               offline=offline, cap=cap, decoded=dec_out, decode_err=dec_err,
               decode_status=decoder.returncode,
               times=dict(total=t_dec - t0, controller_exit=t_ctl - ctl.started, emulator_exit=t_emu - t_ctl,
                          decode_after_capture=t_dec - t_emu, offline=t_off, lockstep_loop=run_s))


def test_lockstep_on_vcan0_equals_fjr_sim_bit_for_bit(lockstep_run, vcan_report):
    r = lockstep_run
    ctl, emu = r["ctl"], r["emu"]
    assert r["ctl_status"] == 0, ctl.tail()
    assert r["emu_status"] == 0, emu.tail()
    no_traceback(ctl)
    no_traceback(emu)
    from fjr_rt.hil import compare_with_offline

    steps = int(round(LOCKSTEP_DURATION / 0.001))
    assert len(r["offline"].data) == steps + 1
    n, dth, du, dTh = compare_with_offline(r["base"], r["offline"])
    assert n == steps + 1, f"compared {n} cycles, expected {steps + 1}"
    assert (dth, du, dTh) == (0.0, 0.0, 0.0), f"max |dtheta| {dth}, |du| {du}, |dTheta| {dTh}"
    s, es = ctl.summary(), emu.summary()
    assert s["state"] == "stopped" and s["fault_reason"] is None, s
    assert s["cycles_recorded"] == steps + 1
    assert es["latches"] == 0 and es["stop_signal"] == "SIGTERM", es
    for d in (s, es):
        counts = d["frames_received"]["counts"]
        assert counts["ERROR"] == counts["WRONG_SEQUENCE"] == counts["REPEATED"] == 0, counts
        assert d["send_errors"] == 0, d
    t = r["times"]
    vcan_report(f"lock-step case {CASE}, {LOCKSTEP_DURATION} s on socketcan vcan0 ({WHERE}): {n} cycles equal "
                f"fjr-sim bit for bit; controller start->exit {t['controller_exit']:.0f} s, "
                f"lock-step loop {t['lockstep_loop']:.1f} s "
                f"({t['lockstep_loop'] / max(n, 1) * 1e3:.1f} ms/cycle), offline sim {t['offline']:.1f} s, "
                f"fixture total {t['total']:.0f} s")


def test_candump_capture_decodes_and_matches_the_counters(lockstep_run, vcan_channel, vcan_report):
    r = lockstep_run
    cap, ctl, emu = r["cap"], r["ctl"], r["emu"]
    assert r["ctl_status"] == 0 and r["emu_status"] == 0, ctl.tail() + emu.tail()
    assert cap.proc.returncode == 0, f"candump exited with {cap.proc.returncode}: {cap.lines[-5:]}"
    drops = [line for line in cap.lines if "DROPCOUNT" in line or "dropped" in line]
    assert not drops, f"candump dropped frames: {drops}"
    frames = cap.frames()
    others = [line for line in cap.lines if not re.fullmatch(r"\(\d+\.\d+\) \S+ [0-9A-F]{3}#[0-9A-F]*", line)]
    assert not others, f"unexpected candump output: {others[:10]}"
    assert all(ch == vcan_channel for _, ch, _ in frames)

    # the processes' own counters (frames actually sent) = what the bus carried
    s, es = ctl.summary(), emu.summary()
    sent = Counter(s["frames_sent"]) + Counter(es["frames_sent"])
    assert sum(sent.values()) == s["frames_sent_total"] + es["frames_sent_total"]
    by_id = Counter(int(f.split("#")[0], 16) for _, _, f in frames)
    expected = {FRAME_IDS[name]: n for name, n in sent.items()}
    assert len(frames) == sum(sent.values()), (
        f"candump captured {len(frames)} frames, the processes sent {sum(sent.values())}: "
        f"captured per id {dict(by_id)}, sent per message {dict(sent)}")
    assert dict(by_id) == expected, f"captured per id {dict(by_id)} != sent {dict(sent)}"

    # python -m cantools decode with the project's DBC reads every captured frame
    assert r["decode_status"] == 0, r["decode_err"][-3000:]
    out = r["decoded"].splitlines()
    assert len(out) == len(frames), f"{len(out)} decoded lines for {len(frames)} frames"
    names = "|".join(FRAME_IDS)
    bad = [line for line in out if not re.search(rf" :: ({names})\(", line)]
    assert not bad, f"{len(bad)} frames not decoded, e.g. {bad[:5]}"
    decoded_names = Counter(re.search(rf" :: ({names})\(", line).group(1) for line in out)
    assert dict(decoded_names) == dict(sent)
    text = r["decoded"]
    for sig in ("cycle:", "theta1:", "theta_m2:", "ia1:", "cmd_seq_echo:", "u1:", "enable1:",
                "cmd_seq:", "session_nonce:", "peer_nonce_lo:", "state:"):
        assert sig in text, f"signal {sig[:-1]} not in cantools' output"
    vcan_report(f"candump -L {vcan_channel}: {len(frames)} frames = frames_sent of both processes "
                f"({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))}); cantools decode of the "
                f"capture {r['times']['decode_after_capture']:.0f} s after the processes ended ({WHERE})")


# -- real-time pair, then vcan0 down -------------------------------------------------------
def test_realtime_run_then_vcan0_down_fails_safe(vcan_channel, vcan_link, tmp_path, guest_timeout,
                                                 vcan_report):
    # Watchdogs of 200 periods: 0.2 s at a host's 1 ms; 2 s at the guest's 10 ms, generous enough
    # that the loaded, emulated guest does not trip them while the bus is up (the test checks the
    # fault comes after the bus went down), short enough that the command the emulator holds
    # until its watchdog latches cannot drive the plant out of its envelope (40 V takes 5.7 s).
    wd = 200
    ts = GUEST_TS if IN_GUEST else 0.001
    # and a session timeout beyond the guest's stalls (the default 1 s releases the session there)
    cfg = [overlay(tmp_path / "bus.yaml", watchdog_periods=wd, startup_timeout=guest_timeout(10),
                   session_timeout=guest_timeout(10)), *guest_period(tmp_path / "period.yaml")]
    run_for = 5.0 if IN_GUEST else 1.0  # s of real-time operation before the bus goes down
    t0 = time.monotonic()
    emu = start_node("emulator", tmp_path, vcan_channel, "realtime", cfg)
    ctl = start_node("controller", tmp_path, vcan_channel, "realtime", cfg, duration=guest_timeout(6))
    nodes = [emu, ctl]
    try:
        wait_until(lambda: ctl.event("state", new="operational") and emu.event("state", new="operational"),
                   guest_timeout(10), "both processes operational", nodes)
        t_op = time.monotonic()
        time.sleep(run_for)
        assert ctl.alive() and emu.alive(), "a process ended before the bus went down\n" + ctl.tail() + emu.tail()
        assert not ctl.event("state", new="fault") and not emu.event("state", new="fault"), (
            "fault before the bus went down\n" + ctl.tail() + emu.tail())
        t_down = time.time()
        vcan_link("down")
        ctl_status = ctl.wait(timeout=guest_timeout(3))
        t_ctl = time.time() - t_down
        # the emulator either ends on the bus error by itself or latches its drive (no commands)
        wait_until(lambda: (not emu.alive()) or emu.event("drive_latched"), guest_timeout(3),
                   "the emulator to stop or latch", [])
        emu_self = not emu.alive()
        if emu.alive():
            time.sleep(0.5)
            emu.popen.send_signal(signal.SIGTERM)
        emu_status = emu.wait(timeout=guest_timeout(2))
        t_emu = time.time() - t_down
    finally:
        for n in nodes:
            n.kill()
        vcan_link("up")  # for the tests after this one (the fixture checks it again)

    # -- controller: FAULT, zero-voltage stop commands attempted, clean exit, intact record
    no_traceback(ctl)
    assert ctl_status in (0, 3), f"controller exit status {ctl_status}\n{ctl.tail()}"
    s = ctl.summary()
    assert s["state"] == "fault" and s["fault_reason"] in ("bus_error", "feedback_timeout"), s
    fault = ctl.event("state", new="fault")
    assert fault and fault["reason"] == s["fault_reason"] and fault["t"] >= t_down, fault
    assert ctl.event("bus_error"), "no bus_error event in the controller's events.jsonl"
    assert ctl.event("stop", state="fault"), "no stop event"
    # fault() sends 3 CMD(u=0, enable=0) then EMCY and a heartbeat: all fail on a dead bus
    assert s["send_errors"] >= 3, s
    cols, c = trace_rows(ctl)
    assert len(c) == s["cycles_recorded"] > 0
    # -- emulator: no traceback, zero volts (ended on the bus error, or latched), clean exit
    no_traceback(emu)
    es = emu.summary()
    ecols, e = trace_rows(emu)
    assert len(e) > 0
    if emu_self:
        assert emu_status == 3 and es["state"] == "fault" and es["fault_reason"] == "bus_error", es
        assert emu.event("state", new="fault", reason="bus_error")
    else:
        assert emu_status == 0 and es["stop_signal"] == "SIGTERM", (es, emu.event("envelope_exceeded"))
        latched = emu.event("drive_latched")
        assert latched and latched["t"] >= t_down and latched["reason"] == "command_timeout", latched
        assert es["latched"], es
        last = e[-1]
        assert last[ecols.index("latched")] == 1
        assert last[ecols.index("u1")] == 0.0 and last[ecols.index("u2")] == 0.0
    assert emu.event("stop"), "no stop event in the emulator's events.jsonl"

    # -- report the real-time run (timing in an emulated guest is not meaningful)
    from fjr_rt.runtime.timing import format_timing

    rx = s["frames_received"]["counts"]
    vcan_report(f"real-time case {CASE} on vcan0 ({WHERE}, --no-rt, period {ts * 1e3:g} ms, watchdog {wd} periods): operational "
                f"{t_op - t0:.0f} s after the start, bus taken down {run_for:.0f} s later; "
                f"{s['cycles_recorded']} cycles recorded, {s['timing']['skipped_periods']} periods skipped, "
                f"{s['feedback_sets']} feedback sets; received "
                + ", ".join(f"{k} {v}" for k, v in rx.items() if v))
    for role, d in (("controller", s), ("emulator", es)):
        for line in format_timing(role, d["timing"]).splitlines():
            vcan_report("  " + line.strip())
    vcan_report(f"vcan0 down: controller FAULT ({s['fault_reason']}), exit {ctl_status} {t_ctl:.1f} s later, "
                f"{s['send_errors']} failed sends; emulator "
                + (f"ended by itself ({es['fault_reason']}), exit {emu_status}" if emu_self
                   else f"latched ({latched['reason']}), exit {emu_status} on SIGTERM")
                + f" {t_emu:.1f} s after the link went down")
