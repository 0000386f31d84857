"""Reliability suite: the real fjr-controller / fjr-emulator processes under injected faults.

    python -m fjr_rt.reliability [--quick] [--out DIR] [--only NAME ...] [--soak [SECONDS]]

Writes ``DIR/reliability.md`` (the table) and ``DIR/reliability.json`` (every figure), default
``runs/reliability``. Every run is two processes on a private ``udp_multicast`` group and port
(SocketCAN is not needed), case 1, real-time mode at 1 kHz unless the row says otherwise,
faults from ``--fault`` (:mod:`fjr_rt.faults`, seeded). ``--soak`` adds the long soak (default
600 s) with one CPU loaded by ``stress-ng --cpu 1`` (or a busy Python process when stress-ng is
missing); it is not part of CI.

Columns (see docs/reliability.md): injected = what the fault layer did; rejected = what the
receivers classified (REPEATED / WRONG_SEQUENCE / ERROR by reason) at the controller (ctl) and
the emulator (emu); stale = control cycles whose newest feedback set was older than 1.5
periods (ctl) / emulator periods without a new command while the drive was on (emu); detect /
safe = ms from the fault's onset to its detection (a fault or latch event) and to 0 V at the
drive; tracking = RMS tracking error over the recorded cycles relative to the clean run over
the same cycles; unrecorded = control cycles run but missing from trace.csv (overrun-skipped
periods are not run; they are counted, and the cycle-index gaps must equal that count).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .pair import Pair, private_bus, read_json
from .runtime.recorder import read_events, read_trace

#: Working directory of the child processes (the checkout, so relative config paths resolve).
REPO = Path(__file__).resolve().parent.parent

TS = 0.001
TOLERANT = {"watchdog_periods": 50}  # 50 ms watchdogs instead of 3 periods (both processes)
PATIENT = {"watchdog_periods": 200}  # rows about frame classification: ride out scheduling stalls


def yaml_overlay(path: Path, bus: dict | None) -> list[str]:
    if not bus:
        return []
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("bus:\n" + "".join(f"  {k}: {v}\n" for k, v in bus.items()))
    return ["--config", str(path)]


# -- processes (the pair harness, fjr_rt.pair) -------------------------------------------
def make_pair(out: Path, mode: str = "realtime", duration: float = 3.0,
              ctl_fault: str | None = None, emu_fault: str | None = None,
              ctl_bus: dict | None = None, emu_bus: dict | None = None, case: int = 1) -> Pair:
    """The processes of one row's run on a private udp_multicast bus, in a fresh ``out``;
    outputs in ``out/<name>.stderr``. Start them with ``start_both()`` or one by one."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    ctl = (yaml_overlay(out / "ctl.yaml", ctl_bus) + (["--fault", ctl_fault] if ctl_fault else [])
           + ["--duration", str(duration)])
    emu = yaml_overlay(out / "emu.yaml", emu_bus) + (["--fault", emu_fault] if emu_fault else [])
    return Pair(out, private_bus(), mode=mode, case=case, controller_args=ctl, emulator_args=emu)


def time_limit(duration: float) -> float:
    """How long a row's controller may run before it is stopped, s."""
    return 90.0 + 3.0 * duration


# -- figures ---------------------------------------------------------------------------
@dataclass
class Side:
    """What one process's record says."""

    dir: Path
    summary: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    cols: tuple = ()
    data: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @classmethod
    def load(cls, d: Path) -> Side:
        s = cls(d, read_json(d / "summary.json"), read_events(d / "events.jsonl"))
        if (d / "trace.csv").exists():
            s.cols, s.data = read_trace(d / "trace.csv")
        return s

    def col(self, name: str) -> np.ndarray:
        return self.data[:, self.cols.index(name)] if len(self.data) else np.zeros(0)

    def first(self, event: str, after: float = -math.inf, **match) -> dict | None:
        for e in self.events:
            if e.get("event") == event and e["t"] >= after and all(e.get(k) == v for k, v in match.items()):
                return e
        return None

    def count(self, event: str, **match) -> int:
        return sum(1 for e in self.events if e.get("event") == event
                   and all(e.get(k) == v for k, v in match.items()))

    @property
    def rx(self) -> dict:
        return self.summary.get("frames_received", {})

    def rejected(self) -> str:
        c = self.rx.get("counts", {})
        errs = self.rx.get("errors", {})
        parts = []
        for k, short in (("REPEATED", "REP"), ("WRONG_SEQUENCE", "WSEQ")):
            if c.get(k):
                parts.append(f"{short} {c[k]}")
        if c.get("ERROR"):
            parts.append(f"ERR {c['ERROR']} (" + ", ".join(f"{k} {v}" for k, v in sorted(errs.items())) + ")")
        if self.rx.get("lost"):
            parts.append(f"gaps {self.rx['lost']}")
        return ", ".join(parts) or "0"


def injected(*sides: Side) -> tuple[str, dict]:
    total: dict[str, int] = {}
    parts = []
    for s in sides:
        f = s.summary.get("faults")
        if not f:
            continue
        for d in ("tx", "rx"):
            for k, v in f.get(d, {}).items():
                if k in ("frames", "injected") or not v:
                    continue
                total[f"{d}.{k}"] = total.get(f"{d}.{k}", 0) + v
                who = {"controller": "ctl", "emulator": "emu"}.get(str(s.summary.get("role")), "?")
                parts.append(f"{who} {d} {k} {v}/{f[d]['frames']}")
    return ("; ".join(parts) or "0"), total


def stale_ctl(ctl: Side) -> int:
    age = ctl.col("fb_age")
    return int(np.sum(age > 1.5 * TS)) if age.size else 0


def stale_emu(emu: Side) -> int:
    if not len(emu.data):
        return 0
    seq, on, lat = emu.col("cmd_seq"), emu.col("enabled"), emu.col("latched")
    same = np.r_[False, seq[1:] == seq[:-1]]
    return int(np.sum(same & (on > 0) & (lat == 0)))


def unrecorded(ctl: Side) -> tuple[int, str]:
    """(cycles run but not in trace.csv, note on skipped periods)."""
    rows = len(ctl.data)
    run = ctl.summary.get("cycles_recorded", rows)
    skipped = ctl.summary.get("timing", {}).get("skipped_periods", 0)
    cyc = ctl.col("cycle").astype(int)
    gaps = int(np.sum(np.diff(cyc) - 1)) if cyc.size > 1 else 0
    # an overrun after the last recorded cycle skips periods that leave no gap behind
    tail = sum(e.get("skipped", 0) for e in ctl.events
               if e.get("event") == "overrun" and cyc.size and e.get("cycle") == int(cyc[-1]))
    events = sum(e.get("skipped", 0) for e in ctl.events if e.get("event") == "overrun")
    note = f"skipped {skipped}"
    if gaps + tail != skipped or events != skipped:
        note += f" but index gaps {gaps} + {tail} after the last row, overrun events {events}"
    return int(run - rows), note


def tracking(ctl: Side, clean: Side | None) -> float:
    if clean is None or not len(ctl.data) or not len(clean.data):
        return math.nan
    a = {int(c): (e1, e2) for c, e1, e2 in zip(ctl.col("cycle"), ctl.col("E1"), ctl.col("E2"))}
    b = {int(c): (e1, e2) for c, e1, e2 in zip(clean.col("cycle"), clean.col("E1"), clean.col("E2"))}
    common = sorted(set(a) & set(b))
    if len(common) < 10:
        return math.nan
    ea = np.array([a[k] for k in common])
    eb = np.array([b[k] for k in common])
    rb = math.sqrt(float(np.mean(eb ** 2)))
    return math.sqrt(float(np.mean(ea ** 2))) / rb if rb > 0 else math.nan


def safe_time(emu: Side, onset: float) -> float | None:
    """Wall time of the first emulator period from ``onset`` on with 0 V applied and the drive off."""
    if not len(emu.data):
        return None
    wall, u1, u2 = emu.col("wall"), emu.col("u1"), emu.col("u2")
    on, lat = emu.col("enabled"), emu.col("latched")
    ok = (wall >= onset) & (u1 == 0) & (u2 == 0) & ((lat > 0) | (on == 0))
    i = np.flatnonzero(ok)
    return float(wall[i[0]]) if i.size else None


def behaviour(ctl: Side, emu: Side) -> str:
    parts = []
    st = ctl.summary.get("state")
    n = ctl.summary.get("cycles_recorded", len(ctl.data))
    steps = ctl.summary.get("steps")
    if st == "fault":
        e = ctl.first("state", new="fault") or {}
        where = f" at cycle {e['detail']}" if ctl.summary.get("fault_reason") in ("feedback_timeout", "invalid_data") \
            and "detail" in e else ""
        parts.append(f"ctl FAULT {ctl.summary.get('fault_reason')}{where} ({n}/{steps} cycles)")
    elif st:
        parts.append(f"ctl ran {n}/{steps} cycles, no fault")
    else:
        parts.append("ctl: no summary (killed)")
    stop = (ctl.first("stop") or {}).get("t", math.inf)  # the emulator latches after the controller stops
    lats = [e for e in emu.events if e.get("event") == "drive_latched" and e["t"] < stop]
    if lats:
        reasons = sorted({e.get("reason") for e in lats})
        ren = sum(1 for e in emu.events if e.get("event") == "drive_reenabled" and e["t"] < stop)
        parts.append(f"emu latched x{len(lats)} ({', '.join(reasons)}), re-enabled x{ren}")
    elif emu.summary:
        parts.append("emu never latched while ctl ran")
    return "; ".join(parts)


@dataclass
class Row:
    name: str
    fault: str
    size: str
    did: str
    injected: str
    rejected: str
    stale: str
    detect_ms: str = "-"
    safe_ms: str = "-"
    tracking: str = "-"
    unrecorded: str = "-"
    verdict: str = ""
    figures: dict = field(default_factory=dict)


def ms(a: float | None, b: float | None) -> str:
    return "-" if a is None or b is None else f"{(b - a) * 1e3:.1f}"


def standard_row(name: str, fault: str, size: str, out: Path, clean: Side | None,
                 status: dict, expect: str = "", onset: float | None = None, verdict: str | None = None,
                 emu_dir: str = "emulator") -> tuple[Row, Side, Side]:
    ctl, emu = Side.load(out / "controller"), Side.load(out / emu_dir)
    inj_text, inj = injected(ctl, emu)
    un, note = unrecorded(ctl) if ctl.summary else (0, "no summary")
    det = safe = None
    if onset is not None:
        cands = [e["t"] for e in (ctl.first("state", after=onset, new="fault"),
                                  emu.first("drive_latched", after=onset)) if e]
        det = min(cands) if cands else None
        safe = safe_time(emu, onset)
    tr = tracking(ctl, clean)
    row = Row(name, fault, size, behaviour(ctl, emu), inj_text,
              f"ctl {ctl.rejected()}; emu {emu.rejected()}",
              f"ctl {stale_ctl(ctl)}/{len(ctl.data)}; emu {stale_emu(emu)}/{len(emu.data)}",
              ms(onset, det), ms(onset, safe), "-" if math.isnan(tr) else f"{tr:.2f}",
              f"{un} ({note})", verdict if verdict is not None else expect,
              {"status": status, "injected": inj, "controller": ctl.summary, "emulator": emu.summary,
               "stale_ctl": stale_ctl(ctl), "stale_emu": stale_emu(emu), "tracking_ratio": tr,
               "unrecorded": un, "onset": onset, "detect": det, "safe": safe})
    return row, ctl, emu


# -- scenarios ---------------------------------------------------------------------------
class Suite:
    def __init__(self, out: Path, quick: bool) -> None:
        self.out = out
        self.quick = quick
        self.dur = 2.0 if quick else 5.0
        self.rows: list[Row] = []
        self.clean: dict[str, Side] = {}

    def add(self, row: Row) -> None:
        self.rows.append(row)
        print(f"  {row.name:<22} {row.did}  | injected {row.injected} | rejected {row.rejected} "
              f"| stale {row.stale} | detect {row.detect_ms} ms safe {row.safe_ms} ms "
              f"| tracking {row.tracking} | unrecorded {row.unrecorded} | {row.verdict}", flush=True)

    def pair(self, name: str, **kw) -> tuple[Pair, dict]:
        kw.setdefault("duration", self.dur)
        p = make_pair(self.out / name, **kw)
        return p, p.run(time_limit(kw["duration"]))

    # clean baselines
    def clean_runs(self) -> None:
        for label, bus in (("default", None), ("tolerant", TOLERANT)):
            name = f"clean-{label}"
            p, st = self.pair(name, ctl_bus=bus, emu_bus=bus)
            row, ctl, _ = standard_row(name, "none (clean run)", f"watchdog {'3' if bus is None else '50'} periods",
                                       p.out, None, st)
            self.clean[label] = ctl
            row.tracking = "1 (reference)"
            self.add(row)

    def loss(self) -> None:
        rates = (0.01, 0.05, 0.20)
        for label, bus in (("default", None), ("tolerant", TOLERANT)):
            for d, arrow in (("tx", "ctl->emu (CMD)"), ("rx", "emu->ctl (feedback)")):
                for r in rates:
                    name = f"loss-{d}-{int(r * 100)}-{label}"
                    p, st = self.pair(name, ctl_fault=f"drop={r},dir={d},seed={int(r * 1000)}",
                                      ctl_bus=bus, emu_bus=bus)
                    row, ctl, emu = standard_row(
                        name, f"frame loss {arrow}", f"{r:.0%}, watchdog {'3' if bus is None else '50'} periods",
                        p.out, self.clean.get(label), st)
                    ok = ctl.summary.get("state") in ("fault", "stopped") and emu.summary
                    row.verdict = ("completed" if ctl.summary.get("state") == "stopped" else
                                   "failed safe (designed watchdog)" if ok else "CHECK: no summary")
                    self.add(row)

    def dup_reorder(self) -> None:
        for kind, rate in (("dup", 0.05), ("reorder", 0.05)):
            name = f"{kind}-5"
            p, st = self.pair(name, ctl_fault=f"{kind}={rate},seed=11", ctl_bus=PATIENT, emu_bus=PATIENT)
            row, ctl, emu = standard_row(name, "duplicated frames" if kind == "dup" else "reordered frames (swap with next)",
                                         f"{rate:.0%} both directions, watchdog 200", p.out, self.clean.get("tolerant"), st)
            f = ctl.summary.get("faults") or {}
            tx, rx = f.get("tx", {}).get({"dup": "duplicated", "reorder": "reordered"}[kind], 0), \
                f.get("rx", {}).get({"dup": "duplicated", "reorder": "reordered"}[kind], 0)
            ec, cc = emu.rx.get("counts", {}), ctl.rx.get("counts", {})
            base = self.clean.get("tolerant")
            bc = base.rx.get("counts", {}) if base else {}
            if kind == "dup":
                row.verdict = (f"REPEATED at emu {ec.get('REPEATED', 0)} vs {tx} CMD-side dups; at ctl "
                               f"{cc.get('REPEATED', 0)} vs {rx} (clean run: {bc.get('REPEATED', 0)}); none applied")
            else:
                row.verdict = (f"WRONG_SEQUENCE at emu {ec.get('WRONG_SEQUENCE', 0)} vs {tx} swaps; at ctl "
                               f"{cc.get('WRONG_SEQUENCE', 0)} vs {rx} (clean run: {bc.get('WRONG_SEQUENCE', 0)});"
                               " the older frame of a swap is never applied")
            row.figures["swaps_or_dups"] = {"tx": tx, "rx": rx}
            self.add(row)

    def corruption(self) -> None:
        target = 10_000 if self.quick else 100_000
        extra = 4
        duration = round(target / (3000 * extra) * 1.6 + 0.5, 1)  # x1.6: cycles skipped under load
        name = "corrupt-rand"
        p, st = self.pair(name, duration=duration, ctl_fault=f"rx.extra={extra},bits=rand,seed=5",
                          ctl_bus=PATIENT, emu_bus=PATIENT)
        row, ctl, emu = standard_row(name, "corrupted frames mixed in (random error pattern)",
                                     f"{extra} corrupted copies per received frame, watchdog 200", p.out,
                                     self.clean.get("tolerant"), st)
        rep = replay_corruption(p.out)
        row.figures["replay"] = rep
        n = rep["corrupted"]
        exp = n / 256
        row.verdict = (f"{n} corrupted: CRC caught {rep['crc_caught']}, CRC passed {rep['crc_passed']} "
                       f"({rep['crc_passed'] / max(n, 1):.5f}; expected ~1/256 = 0.00391, {exp:.0f} frames); of those "
                       f"{rep['caught_later']} rejected by counter/range/reserved checks, "
                       f"{rep['accepted_corrupted']} ACCEPTED corrupted "
                       f"({rep['accepted_corrupted'] / max(n, 1):.2e}); replay matches the controller's counts: "
                       f"{rep['replay_matches']}")
        self.add(row)

    def silence(self) -> None:
        for policy, emu_wd in (("reenable", 10), ("fault", 30)):
            name = f"silence-{policy}"
            dur = 4.0
            p, st = self.pair(name, duration=dur, ctl_fault="silence=1.5:0.2",
                              ctl_bus={"watchdog_periods": 500, "on_drive_fault": policy},
                              emu_bus={"watchdog_periods": emu_wd})
            ctl0 = Side.load(p.out / "controller")
            f = (ctl0.summary.get("faults") or {}).get("silence", {})
            onset, end = f.get("start_wall"), f.get("end_wall")
            row, ctl, emu = standard_row(name, "bus silence at the controller (both directions)",
                                         f"200 ms (emu watchdog {emu_wd} ms, ctl 500 ms), on_drive_fault={policy}",
                                         p.out, self.clean.get("tolerant"), st, onset=onset)
            row.verdict = check_reenable(emu, onset, end, policy, ctl)
            self.add(row)

    def kill_emulator(self) -> None:
        for label, wd in (("feedback-timeout", 50), ("peer-restart", 120_000)):
            name = f"kill-emulator-{label}"
            p = make_pair(self.out / name, duration=150.0, ctl_bus={"watchdog_periods": wd}, emu_bus=TOLERANT)
            emu0, ctl_p = p.start_both()
            e = emu0.wait_event("run_started", 120)
            time.sleep(1.0)
            onset = time.time()
            emu0.kill()
            emu2_p = p.start("emulator", "emulator2")
            # the restarted emulator takes seconds to start here; give it time, then stop the run
            up = emu2_p.wait_event("start", 120)
            end = time.time() + 3.0
            while time.time() < end and ctl_p.alive():
                time.sleep(0.1)
            ctl_p.signal(signal.SIGTERM)
            st = p.finish(time_limit(150.0))
            row, ctl, emu = standard_row(name, "emulator killed (SIGKILL) and restarted mid-run",
                                         f"ctl watchdog {wd} periods ({wd * TS:g} s)", p.out,
                                         self.clean.get("tolerant"), st, onset=onset if e else None)
            emu2 = Side.load(p.out / "emulator2")
            e2_start = (emu2.first("start") or {}).get("t")
            fault = ctl.first("state", new="fault") or {}
            after = 0
            if e2_start and len(ctl.data):
                w = ctl.col("wall")
                after = int(np.sum((w > e2_start) & (w < fault.get("t", math.inf))
                                   & (ctl.col("fb_age") < 1.5 * TS)))
            volts = int(np.sum((np.abs(emu2.col("u1")) > 0) | (np.abs(emu2.col("u2")) > 0))) if len(emu2.data) else 0
            row.verdict = (f"ctl {ctl.summary.get('state')} ({ctl.summary.get('fault_reason')}), "
                           f"{1e3 * (fault['t'] - onset):.0f} ms after the kill; " if fault else
                           f"ctl {ctl.summary.get('state')} (no fault); ")
            up_text = f"{e2_start - onset:.1f} s after the kill" if e2_start else "never (run ended first)"
            row.verdict += (f"restarted emulator up {up_text}; "
                            f"{after} control cycles ran on its feedback before the fault; "
                            f"it applied non-zero volts in {volts} periods; "
                            f"{'NEVER resumed silently' if fault and after == 0 and volts == 0 else 'CHECK'}")
            row.figures["restart"] = {"emulator2_start": e2_start, "cycles_after": after, "volts_periods": volts,
                                      "emulator2": emu2.summary, "up": bool(up)}
            self.add(row)

    def kill_controller(self) -> None:
        name = "kill-controller"
        p = make_pair(self.out / name, duration=12.0,
                      ctl_bus={"watchdog_periods": 50, "on_drive_fault": "reenable"})
        emu_p, ctl_p = p.start_both()
        e = emu_p.wait_event("run_started", 90)
        time.sleep(1.5)
        onset = time.time()
        ctl_p.kill()
        time.sleep(1.0)
        st = p.finish(time_limit(12.0))
        row, ctl, emu = standard_row(name, "controller killed (SIGKILL) mid-run", "emu watchdog 3 periods",
                                     p.out, self.clean.get("tolerant"), st, onset=onset if e else None)
        row.verdict = check_controller_kill(p.out, emu, onset)
        self.add(row)

    def config_matrix(self) -> None:
        results = run_config_matrix(self.out / "config-matrix")
        bad = [r for r in results if not r["ok"]]
        row = Row("config-matrix", "malformed config", f"{len(results)} files x CLIs",
                  f"{len(results) - len(bad)}/{len(results)} one-line errors naming the key, exit 2",
                  "-", "-", "-", verdict="all pass" if not bad else f"FAIL: {bad}",
                  figures={"results": results})
        self.add(row)

    def soak(self, seconds: float, watchdog: int = 1000) -> dict:
        return run_soak(self.out / "soak", seconds, watchdog)

    # -- a hostile bus (issue 12): a third node on the group ----------------------------
    def _hostile_pair(self, name: str, third=None, duration: float | None = None, ctl_bus=None, emu_bus=None,
                      background: list[str] | None = None, keep_third: bool = False) -> tuple[Pair, dict, dict]:
        """Pair with ``third(pair)`` run once both are operational (returns its figures), or
        with ``background`` (fjr_rt.hostile arguments) running from before the emulator starts
        until the controller has ended: the whole run under it."""
        dur = duration or self.dur
        p = make_pair(self.out / name, duration=dur, ctl_bus=ctl_bus or TOLERANT, emu_bus=emu_bus or TOLERANT)
        bg = None
        if background:
            bg = subprocess.Popen([sys.executable, "-m", "fjr_rt.hostile", *background, "--channel", p.bus.channel,
                                   "--port", str(p.bus.port), "--duration", "600"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
            time.sleep(1.0)  # flooding before the pair starts
        _emu, ctl = p.start_both()
        fig: dict = {}
        third_fig: dict = {}
        if third is not None and ctl.wait_event("state", 120, new="operational"):
            third_fig = fig = third(p) or {}
        try:
            ctl.wait(time_limit(dur))
        except subprocess.TimeoutExpired:
            pass
        if bg is not None:
            bg.send_signal(signal.SIGTERM)
            try:
                out, _err = bg.communicate(timeout=30)
                fig = json.loads(out)
            except (subprocess.TimeoutExpired, ValueError):
                bg.kill()
                bg.communicate()
        st = p.finish(time_limit(dur))
        p.cleanup()
        if keep_third and background:
            fig["third"] = third_fig
        return p, st, fig

    def _hostile(self, p: Pair, *args: str, timeout: float = 700) -> dict:
        out = subprocess.run([sys.executable, "-m", "fjr_rt.hostile", *args, "--channel", p.bus.channel,
                              "--port", str(p.bus.port)], capture_output=True, text=True, timeout=timeout, cwd=REPO)
        try:
            return json.loads(out.stdout)
        except ValueError:
            return {"error": out.stderr[-500:]}

    def _iface(self, side: Side) -> str:
        i = side.summary.get("interface") or {}
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(i.get("rejected_by_reason", {}).items()))
        parts = [f"rejected {i.get('rejected', 0)}" + (f" ({reasons})" if i.get("rejected") else ""),
                 f"foreign {i.get('foreign', 0)}"]
        return ", ".join(parts)

    def _p99(self, side: Side) -> float | None:
        pe = (side.summary.get("timing") or {}).get("period_error") or {}
        return pe.get("p99_us")

    def hostile_bus(self) -> None:
        ref_p, ref_st, _ = self._hostile_pair("hostile-clean")
        ref, _, _ = standard_row("hostile-clean", "none (reference for the rows below)", "watchdog 50 periods",
                                 ref_p.out, self.clean.get("tolerant"), ref_st)
        ref_ctl = Side.load(ref_p.out / "controller")
        p99_ref = self._p99(ref_ctl)
        ref.verdict = f"controller p99 period error {p99_ref:.0f} us" if p99_ref else "no timing"
        self.add(ref)

        # malformed datagrams, by multicast and by unicast to the port
        def malformed(p: Pair) -> dict:
            time.sleep(0.5)
            m = self._hostile(p, "malformed", "--repeat", "20", "--gap", "0.002")
            port = p.bus.port
            u = subprocess.run([sys.executable, "-m", "fjr_rt.hostile", "malformed", "--channel", "127.0.0.1",
                                "--port", str(port), "--repeat", "5"], capture_output=True, text=True,
                               timeout=120, cwd=REPO)
            return {"multicast": m, "unicast": json.loads(u.stdout) if u.stdout else {}}

        p, st, fig = self._hostile_pair("hostile-malformed", malformed)
        row, ctl, emu = standard_row("hostile-malformed", "malformed datagrams (not msgpack, truncated, not a map, "
                                     "ID 0x800, DLC 8 with 3 bytes, unknown key, empty)",
                                     f"{fig.get('multicast', {}).get('total', 0)} multicast + "
                                     f"{fig.get('unicast', {}).get('total', 0)} unicast to the port",
                                     p.out, self.clean.get("tolerant"), st)
        row.injected = f"{fig.get('multicast', {}).get('total', 0)} + {fig.get('unicast', {}).get('total', 0)} datagrams"
        row.rejected = f"ctl {self._iface(ctl)}; emu {self._iface(emu)}"
        ok = all(s.summary.get("state") in ("stopping", "stopped") for s in (ctl, emu))
        row.verdict = (f"both ran on ({'no fault' if ok else 'CHECK'}); exits {st}; logged as rx_rejected events "
                       f"(the first 20 per reason in full, then at 10^k): ctl {ctl.count('rx_rejected')}, "
                       f"emu {emu.count('rx_rejected')}")
        row.figures["hostile"] = fig
        self.add(row)

        # foreign-ID floods: 11-bit foreign IDs at 10 000/s and as fast as one sender goes
        for label, kind, rate in (("10k", "std-foreign", 10_000), ("max", "std-foreign", 0)):
            name = f"hostile-flood-foreign-{label}"
            p, st, fig = self._hostile_pair(name, background=["flood", "--ids", kind, "--rate", str(rate)])
            row, ctl, emu = standard_row(name, "flood of foreign 11-bit IDs (none of the protocol's)",
                                         f"{'as fast as one sender goes' if not rate else f'{rate} frames/s'}: "
                                         f"{fig.get('rate_achieved', '?')} frames/s sent",
                                         p.out, self.clean.get("tolerant"), st)
            row.injected = f"{fig.get('sent', 0)} frames in {fig.get('duration_s', 0)} s"
            row.rejected = f"ctl {self._iface(ctl)}; emu {self._iface(emu)}"
            p99 = self._p99(ctl)
            ratio = p99 / p99_ref if p99 and p99_ref else math.nan
            row.verdict = (f"ctl p99 period error {p99 or math.nan:.0f} us = {ratio:.2f} x the reference "
                           f"({p99_ref or math.nan:.0f} us); {ctl.summary.get('state')}")
            row.figures.update({"flood": fig, "p99_us": p99, "p99_ref_us": p99_ref, "p99_ratio": ratio})
            self.add(row)

        # 30 s flood of random 29-bit IDs, as fast as it goes: memory and summary size vs unflooded
        self.flood_memory(30.0)

        # own-ID floods (the protocol's IDs, random data: bad CRC): where it fails safe
        for rate in (1_000, 10_000, 0):
            name = f"hostile-flood-own-{rate or 'max'}"
            p, st, fig = self._hostile_pair(name, background=["flood", "--ids", "own-crc", "--rate", str(rate)])
            row, ctl, emu = standard_row(name, "flood of the protocol's own IDs with random data (bad CRC)",
                                         f"{'as fast as one sender goes' if not rate else f'{rate} frames/s'}: "
                                         f"{fig.get('rate_achieved', '?')} frames/s sent, watchdog 50",
                                         p.out, self.clean.get("tolerant"), st)
            row.injected = f"{fig.get('sent', 0)} frames"
            stop = (ctl.first("stop") or {}).get("t", math.inf)  # the emulator latches after the controller stops
            safe = ctl.summary.get("state") == "fault" or any(
                e.get("event") == "drive_latched" and e["t"] < stop for e in emu.events)
            p99 = self._p99(ctl)
            row.verdict = ((f"FAILED SAFE (ctl {ctl.summary.get('fault_reason')}, emu latches "
                            f"{emu.count('drive_latched')})" if safe else "completed")
                           + f"; ctl p99 period error {p99 or math.nan:.0f} us vs {p99_ref or math.nan:.0f} us; "
                           f"stale ctl {stale_ctl(ctl)}")
            row.figures.update({"flood": fig, "p99_us": p99, "failed_safe": bool(safe)})
            self.add(row)

        self.foreign_sender()

        self.sighup()
        self.fjr_hil_stopped()

    def foreign_sender(self) -> None:
        """CRC-valid CMD frames (the controller's ID) from a third node, every 10 ms over the
        whole run (started before the pair: the processes take seconds to start here)."""
        for policy in ("log", "fault"):
            name = f"hostile-foreign-sender-{policy}"
            bus = {**TOLERANT, "on_foreign_sender": policy}
            p, st, fig = self._hostile_pair(name, ctl_bus=bus, duration=max(self.dur, 8.0),
                                            background=["rogue", "--frame", "CMD", "--count", "100000",
                                                        "--gap", "0.01"])
            ctl0 = Side.load(p.out / "controller")
            first = ctl0.first("foreign_sender")
            row, ctl, emu = standard_row(name, "foreign sender of the controller's CMD ID (CRC-valid, u = 0, "
                                         "enable = 0)", f"every 10 ms over the run; on_foreign_sender: {policy}",
                                         p.out, self.clean.get("tolerant"), st, onset=first["t"] if first else None)
            fs = ctl.summary.get("foreign_sender") or {}
            cmd_id = f"{0x201:X}#"
            logged = sum(1 for line in open(p.out / "controller" / "frames.log") if f" {cmd_id}" in line) \
                if (p.out / "controller" / "frames.log").exists() else 0
            extra = logged - (ctl.summary.get("frames_sent") or {}).get("CMD", 0)
            row.injected = f"{fig.get('sent', 0)} rogue CMD (over the whole run)"
            row.verdict = (f"ctl counted {fs.get('frames', 0)} foreign-sender frames while it ran; its frames.log "
                           f"holds {extra} CMD frames it did not send; {ctl.count('foreign_sender')} events; "
                           f"ctl {ctl.summary.get('state')} ({ctl.summary.get('fault_reason')})")
            row.figures.update({"rogue": fig, "logged_foreign": extra})
            self.add(row)

    def flood_memory(self, seconds: float) -> None:
        res: dict[str, dict[str, Any]] = {}
        for label, flood in (("unflooded", False), ("flooded", True)):
            name = f"hostile-memory-{label}"

            def third(p: Pair) -> dict:
                time.sleep(2.0)
                rss0 = {n: rss_kb(pr.pid) for n, pr in p.procs.items()}
                time.sleep(seconds)
                return {"rss_kb": {n: rss_kb(pr.pid) for n, pr in p.procs.items()}, "rss_start_kb": rss0}

            # no mlockall: it maps everything in (and may be refused), hiding the heap's growth;
            # the flood runs from before the pair starts until the controller ends
            nolock = {**PATIENT, "lock_memory": "false"}
            fig: dict = {}
            p, st, flood_fig = self._hostile_pair(name, third, duration=seconds + 8.0, ctl_bus=nolock,
                                                  emu_bus=nolock,
                                                  background=["flood", "--ids", "ext", "--rate", "0"] if flood else None,
                                                  keep_third=True)
            fig = {**flood_fig.pop("third", {}), **flood_fig}
            sizes = {n: (p.out / n / "summary.json").stat().st_size if (p.out / n / "summary.json").exists() else None
                     for n in ("controller", "emulator")}
            res[label] = {"fig": fig, "summary_bytes": sizes, "status": st, "out": p.out}
        fl, un = res["flooded"], res["unflooded"]
        ctl, emu = Side.load(fl["out"] / "controller"), Side.load(fl["out"] / "emulator")
        d = {n: (fl["fig"].get("rss_kb", {}).get(n) or 0) - (un["fig"].get("rss_kb", {}).get(n) or 0)
             for n in ("controller", "emulator")}
        g = {n: (fl["fig"].get("rss_kb", {}).get(n) or 0) - (fl["fig"].get("rss_start_kb", {}).get(n) or 0)
             for n in ("controller", "emulator")}
        row = Row("hostile-memory", f"{seconds:.0f} s flood of random 29-bit IDs",
                  f"as fast as one sender goes: {fl['fig'].get('rate_achieved', '?')} frames/s sent",
                  behaviour(ctl, emu), f"{fl['fig'].get('sent', 0)} frames",
                  f"ctl {self._iface(ctl)}; emu {self._iface(emu)}", "-",
                  verdict=(f"RSS at the end of the flood minus the unflooded run's at the same time: ctl {d['controller']} kB, "
                           f"emu {d['emulator']} kB (bound 5120); growth during the flood ctl {g['controller']} kB, "
                           f"emu {g['emulator']} kB; summary.json ctl {fl['summary_bytes']['controller']} B, "
                           f"emu {fl['summary_bytes']['emulator']} B (bound 65536)"),
                  figures={"flooded": {k: v for k, v in fl.items() if k != "out"},
                           "unflooded": {k: v for k, v in un.items() if k != "out"}, "rss_delta_kb": d,
                           "rss_growth_kb": g})
        self.add(row)

    def sighup(self) -> None:
        name = "hostile-sighup"
        times = {}

        def hup(p: Pair) -> dict:
            time.sleep(1.0)
            times["t"] = time.time()
            p.procs["controller"].signal(signal.SIGHUP)
            p.procs["controller"].wait(30)
            p.procs["emulator"].signal(signal.SIGHUP)
            return {"sent": time.time()}

        p, st, fig = self._hostile_pair(name, hup, duration=60.0)
        row, ctl, emu = standard_row(name, "SIGHUP to both processes (controller first)", "-", p.out,
                                     self.clean.get("tolerant"), st, onset=times.get("t"))
        last = emu.data[-1] if len(emu.data) else None
        ok_last = last is not None and last[emu.cols.index("u1")] == 0 and last[emu.cols.index("u2")] == 0 \
            and last[emu.cols.index("enabled")] == 0
        row.verdict = (f"exits {st}; stop_signal ctl {ctl.summary.get('stop_signal')}, emu {emu.summary.get('stop_signal')}; "
                       f"emulator trace ends on 0 V, disabled: {'yes' if ok_last else 'NO'}; "
                       f"drive_at_stop {emu.summary.get('drive_at_stop')}")
        self.add(row)

    def fjr_hil_stopped(self) -> None:
        name = "hostile-fjr-hil-sigterm"
        out = self.out / name
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        cfg = out / "bus.yaml"
        cfg.write_text("bus:\n  watchdog_periods: 50\n")
        p = subprocess.Popen([sys.executable, "-m", "fjr_rt.cli.hil", "--case", "1", "--mode", "realtime",
                              "--duration", "60", "--config", str(cfg), "--out", str(out / "run")],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                             start_new_session=True)
        pids: dict[str, int] = {}
        end = time.time() + 120
        while time.time() < end and len(pids) < 2 and p.poll() is None:
            for role in ("controller", "emulator"):
                ev = read_events(out / "run" / role / "events.jsonl")
                if any(e.get("event") == "state" and e.get("new") == "operational" for e in ev):
                    pids[role] = next(e["pid"] for e in ev if e.get("event") == "config")
            time.sleep(0.1)
        time.sleep(1.0)
        t0 = time.time()
        p.send_signal(signal.SIGTERM)
        try:
            _stdout, stderr = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            _stdout, stderr = p.communicate()
        t_exit = time.time() - t0
        time.sleep(2.0)
        alive = [pid for pid in pids.values() if os.path.exists(f"/proc/{pid}")
                 and open(f"/proc/{pid}/stat").read().split(") ")[-1][0] != "Z"]
        ctl, emu = Side.load(out / "run" / "controller"), Side.load(out / "run" / "emulator")
        row = Row(name, "fjr-hil stopped by SIGTERM (to fjr-hil alone)", "-", behaviour(ctl, emu), "-", "-", "-",
                  verdict=(f"exit {p.returncode} after {t_exit:.2f} s; children alive 2 s later: {alive or 'none'}; "
                           f"stop_signal ctl {ctl.summary.get('stop_signal')}, emu {emu.summary.get('stop_signal')}; "
                           f"traceback: {'YES' if 'Traceback' in stderr else 'no'}"),
                  figures={"exit": p.returncode, "t_exit_s": t_exit, "alive": alive, "pids": pids})
        self.add(row)


# -- corruption replay -----------------------------------------------------------------
def replay_corruption(out: Path) -> dict:
    """Replay the controller's received frames through a fresh Receiver (it is deterministic);
    a frame is corrupted when its (ID, data) was never sent by the emulator."""
    import can

    from fjr_rt.protocol import EMULATOR_TX, FrameStatus, Protocol, Receiver

    proto = Protocol()
    ids = {proto.frame_id(n) for n in EMULATOR_TX}
    sent = set()
    with can.LogReader(str(out / "emulator" / "frames.log")) as r:
        for m in r:
            if m.arbitration_id in ids:
                sent.add((m.arbitration_id, bytes(m.data)))
    rx = Receiver(proto, names=list(EMULATOR_TX))
    # the backlog queued before the controller ran is logged but discarded unclassified
    backlog = sum(e.get("frames", 0) for e in read_events(out / "controller" / "events.jsonl")
                  if e.get("event") == "rx_backlog_discarded")
    res: dict[str, Any] = {"corrupted": 0, "crc_caught": 0, "crc_passed": 0, "caught_later": 0, "accepted_corrupted": 0,
           "later_by_class": {}, "genuine": 0}
    with can.LogReader(str(out / "controller" / "frames.log")) as r:
        for m in r:
            if m.arbitration_id not in ids:
                continue
            if backlog > 0:
                backlog -= 1
                continue
            before_crc = rx.error_counts.get("crc", 0)
            _n, _v, status = rx.receive_tuple(m)
            genuine = (m.arbitration_id, bytes(m.data)) in sent
            if genuine:
                res["genuine"] += 1
                continue
            res["corrupted"] += 1
            if rx.error_counts.get("crc", 0) > before_crc:
                res["crc_caught"] += 1
                continue
            res["crc_passed"] += 1
            if status.fresh:
                res["accepted_corrupted"] += 1
            else:
                res["caught_later"] += 1
                key = status.name if status is not FrameStatus.ERROR else f"ERROR {rx.last_error}"
                res["later_by_class"][key] = res["later_by_class"].get(key, 0) + 1
    ctl = read_json(out / "controller" / "summary.json").get("frames_received", {}).get("counts", {})
    mine = {s.name: n for s, n in rx.counts.items()}
    res["replay_counts"] = mine
    res["replay_matches"] = bool(ctl) and all(ctl.get(k, 0) == mine.get(k, 0) for k in mine)
    return res


# -- silence / re-enable check ---------------------------------------------------------
def _emu_commands(out_emu: Path) -> list[tuple[float, int]]:
    """(timestamp, enable) of every CMD frame the emulator logged as received (valid CRC)."""
    import can

    from fjr_rt.protocol import CMD, Protocol

    proto = Protocol()
    fid = proto.frame_id(CMD)
    dec = proto.codecs[CMD].decode
    idx = proto.signal_names(CMD).index("enable1")
    out = []
    with can.LogReader(str(out_emu / "frames.log")) as r:
        for m in r:
            if m.arbitration_id == fid:
                err, _c, vals = dec(bytes(m.data))
                if not err and vals is not None:
                    out.append((m.timestamp, int(vals[idx])))
    return out


def check_reenable(emu: Side, onset: float | None, end: float | None, policy: str, ctl: Side) -> str:
    if onset is None:
        return "CHECK: silence window not reached"
    lat = emu.first("drive_latched", after=onset)
    if lat is None:
        return "CHECK: emulator did not latch during the silence"
    ren = emu.first("drive_reenabled", after=lat["t"])
    if policy == "fault":
        return (f"latched after {1e3 * (lat['t'] - onset):.1f} ms; ctl {ctl.summary.get('state')} "
                f"({ctl.summary.get('fault_reason')}); re-enabled: {'YES (unexpected)' if ren else 'no'}")
    if ren is None:
        return f"latched after {1e3 * (lat['t'] - onset):.1f} ms; never re-enabled (ctl {ctl.summary.get('fault_reason')})"
    cmds = _emu_commands(emu.dir)
    ignored = sum(1 for t, en in cmds if lat["t"] < t < ren["t"] and en)
    disabled = sum(1 for t, en in cmds if lat["t"] < t < ren["t"] and not en)
    w = emu.col("wall")
    held = (w > lat["t"] + 0.002) & (w < ren["t"] - 0.002)
    volts = bool(np.any((emu.col("u1")[held] != 0) | (emu.col("u2")[held] != 0))) if held.any() else False
    return (f"latched {1e3 * (lat['t'] - onset):.1f} ms after onset; after the silence "
            f"{ignored} enabled commands arrived while latched and were NOT applied (0 V held: "
            f"{'no, VIOLATION' if volts else 'yes'}); re-enabled {1e3 * (ren['t'] - end):.1f} ms after the "
            f"silence ended, after {disabled} disabled command(s) (explicit re-enable)")


def check_controller_kill(out: Path, emu: Side, onset: float) -> str:
    """Simulated time from the step that applied the last command to the latch."""
    lat = emu.first("drive_latched", after=onset - 0.5, reason="command_timeout")
    if lat is None or not len(emu.data):
        return "CHECK: no latch after the kill"
    tsim, seq, latched = emu.col("t"), emu.col("cmd_seq"), emu.col("latched")
    i_lat = int(np.searchsorted(tsim, lat["t_sim"] - 1e-9))
    before = np.flatnonzero(latched[:i_lat] == 0)
    if not before.size:
        return "CHECK: no applied command before the latch"
    last_seq = seq[before[-1]]
    first = int(np.flatnonzero(seq[:i_lat] == last_seq)[0])
    t_apply = float(tsim[first]) - TS  # the row at t covers the step [t - h, t]
    sim_ms = (lat["t_sim"] - t_apply) * 1e3
    cmds = [t for t, _en in _emu_commands(out / "emulator") if t <= lat["t"]]
    wall = f", {(lat['t'] - cmds[-1]) * 1e3:.1f} ms wall after its arrival" if cmds else ""
    return (f"0 V latched {sim_ms:.1f} ms of simulated time after the last command took effect{wall}; "
            f"bound 3 periods + 1 step = 4 ms: {'OK' if sim_ms <= 4.0 + 1e-6 else 'LATE'}")


# -- config matrix ---------------------------------------------------------------------
CONFIG_MATRIX = [
    ("unknown key", "controller: {gainz: 1}\n", "controller.gainz"),
    ("wrong type", "controller: {ts: fast}\n", "controller.ts"),
    ("NaN", "controller: {ts: .nan}\n", "controller.ts"),
    ("Inf", "plant: {u_max: .inf}\n", "plant.u_max"),
    ("duplicate key", "controller:\n  ts: 0.001\n  ts: 0.002\n", "controller.ts"),
    ("YAML tag", "controller:\n  ts: !!python/object/apply:os.system [\"true\"]\n", "controller.ts"),
    ("negative physical parameter", "plant:\n  motor: {R: [1.26, -1.26]}\n", "plant.motor.R"),
    ("bus option, wrong type", "bus: {watchdog_periods: two}\n", "bus.watchdog_periods"),
]
CLIS = {"fjr-sim": ["-m", "fjr_rt.cli.sim", "--no-figures"],
        "fjr-controller": ["-m", "fjr_rt.cli.controller", "--interface", "virtual", "--channel", "cm"],
        "fjr-emulator": ["-m", "fjr_rt.cli.emulator", "--interface", "virtual", "--channel", "cm"]}


def run_config_matrix(out: Path) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, (label, text, key) in enumerate(CONFIG_MATRIX):
        path = out / f"bad{i}.yaml"
        path.write_text(text)
        for cli, args in CLIS.items():
            if cli == "fjr-sim" and key.startswith("bus."):
                continue  # fjr-sim ignores the bus section (it is validated by the HIL processes)
            p = subprocess.run([sys.executable, *args, "--config", str(path), "--out", str(out / "o")],
                               capture_output=True, text=True, timeout=120, cwd=REPO)
            lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
            ok = p.returncode == 2 and len(lines) == 1 and key in lines[0]
            results.append({"case": label, "cli": cli, "status": p.returncode,
                            "stderr": lines[0] if lines else "", "lines": len(lines), "ok": ok})
    return results


# -- soak ------------------------------------------------------------------------------
def rss_kb(pid: int) -> int | None:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def run_soak(out: Path, seconds: float, watchdog: int = 1000) -> dict:
    """Real-time 1 kHz for ``seconds`` with one CPU loaded; RSS of both sampled every 5 s."""
    load_cmd = (["stress-ng", "--cpu", "1", "--timeout", f"{int(seconds + 120)}s", "--quiet"]
                if shutil.which("stress-ng") else
                [sys.executable, "-c", "while True: pass"])
    load = subprocess.Popen(load_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wd = {"watchdog_periods": watchdog}
        p = make_pair(out, duration=seconds, ctl_bus=wd, emu_bus=wd)
        emu_p, ctl_p = p.start_both()
        samples = []
        t0 = time.time()
        while ctl_p.alive() and time.time() - t0 < seconds + 180:
            samples.append((time.time() - t0, rss_kb(ctl_p.pid), rss_kb(emu_p.pid)))
            time.sleep(5.0)
        st = p.finish(timeout=60)
    finally:
        load.terminate()
        try:
            load.wait(timeout=10)
        except subprocess.TimeoutExpired:
            load.kill()
    ctl, emu = Side.load(out / "controller"), Side.load(out / "emulator")
    # growth judged after start-up and after the bounded sample buffers have filled (100 s at 1 kHz)
    settle = min(120.0, seconds / 4)
    started = [s for s in samples if s[0] >= settle and s[1] and s[2]]

    def growth(i: int) -> tuple[float, float, float] | None:
        if len(started) < 3:
            return None
        a = np.array([s[i] for s in started], float)
        t = np.array([s[0] for s in started])
        slope = float(np.polyfit(t, a, 1)[0]) * 60.0  # kB per minute
        return float(a[0]), float(a[-1]), slope

    un, note = unrecorded(ctl)
    overrun_events = ctl.count("overrun")
    res = {
        "seconds": seconds, "watchdog_periods": watchdog, "load": " ".join(load_cmd[:3]), "status": st,
        "controller_state": ctl.summary.get("state"), "fault_reason": ctl.summary.get("fault_reason"),
        "cycles_recorded": ctl.summary.get("cycles_recorded"), "steps": ctl.summary.get("steps"),
        "trace_rows": len(ctl.data), "unrecorded": un, "skipped_note": note,
        "overruns": ctl.summary.get("timing", {}).get("overruns"), "overrun_events": overrun_events,
        "emu_overruns": emu.summary.get("timing", {}).get("overruns"),
        "timing_ctl": ctl.summary.get("timing"), "timing_emu": emu.summary.get("timing"),
        "frames_logged": ctl.summary.get("frames_logged"),
        "frames_log_lines": (sum(1 for _ in open(out / "controller" / "frames.log"))
                             if (out / "controller" / "frames.log").exists() else None),
        "rss_settle_s": settle, "rss_ctl_kb": growth(1), "rss_emu_kb": growth(2), "rss_samples": samples,
        "stop_event": bool(ctl.first("stop")), "emu_latches": emu.summary.get("latches"),
        "rx_ctl": ctl.rx.get("counts"), "rx_emu": emu.rx.get("counts"),
    }
    (out / "soak.json").write_text(json.dumps(res, indent=2, default=str) + "\n")
    return res


# -- report ----------------------------------------------------------------------------
HEADER = ("| fault | rate / size | what the system did | injected | rejected (by class) | stale cycles "
          "| detect ms | safe ms | tracking vs clean | unrecorded cycles | check |")


def esc(s: str) -> str:
    return str(s).replace("|", "\\|")


def markdown(rows: list[Row], meta: dict, soak: dict | None) -> str:
    lines = ["# Reliability table", "",
             f"Generated by `{meta['command']}` on {meta['date']} ({meta['host']}: {meta['cpus']} CPUs, "
             f"load average {meta['load']}); bus udp_multicast; case 1, real-time 1 kHz unless stated.", "",
             HEADER, "|" + "---|" * 11]
    for r in rows:
        lines.append("| " + " | ".join(esc(x) for x in (r.fault, r.size, r.did, r.injected, r.rejected, r.stale,
                                                            r.detect_ms, r.safe_ms, r.tracking, r.unrecorded,
                                                            r.verdict)) + " |")
    if soak:
        lines += ["", "## Soak", "", "```", json.dumps({k: v for k, v in soak.items() if k != "rss_samples"},
                                                       indent=1, default=str), "```"]
    return "\n".join(lines) + "\n"


def merge(out: Path, sources: list[Path], soak_json: Path | None) -> None:
    """One table from several suite runs (a later run's row replaces an earlier one of the same
    name); the 'what the system did' and 'injected' texts are recomputed from the run records."""
    rows: dict[str, Row] = {}
    metas = []
    for src in sources:
        d = json.loads(src.read_text())
        metas.append(d["meta"])
        for r in d["rows"]:
            row = Row(**r)
            run = src.parent / row.name
            if (run / "controller").exists():
                ctl, emu = Side.load(run / "controller"), Side.load(run / "emulator")
                row.did = behaviour(ctl, emu)
                if not row.name.startswith("hostile-"):  # a third node's traffic is not the fault layer's
                    row.injected = injected(ctl, emu)[0]
            if row.name == "kill-controller" and (run / "emulator").exists() and row.figures.get("onset"):
                row.verdict = check_controller_kill(run, Side.load(run / "emulator"), row.figures["onset"])
            rows[row.name] = row
    soak = json.loads(soak_json.read_text()) if soak_json else None
    meta = {"command": "; ".join(m["command"] for m in metas), "date": metas[-1]["date"],
            "host": metas[-1]["host"], "cpus": metas[-1]["cpus"], "load": " / ".join(m["load"] for m in metas)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "reliability.md").write_text(markdown(list(rows.values()), meta, soak))
    (out / "reliability.json").write_text(json.dumps({"meta": meta, "rows": [asdict(r) for r in rows.values()],
                                                      "soak": soak}, indent=1, default=str) + "\n")
    print(f"wrote {out / 'reliability.md'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (2 s), 10^4 corrupted frames")
    ap.add_argument("--out", default="runs/reliability")
    ap.add_argument("--only", nargs="*", help="scenarios: clean loss dup corrupt silence kill config hostile")
    ap.add_argument("--soak", nargs="?", const=600.0, type=float, metavar="SECONDS",
                    help="also run the long soak (default 600 s); not in CI")
    ap.add_argument("--soak-only", action="store_true", help="only the soak")
    ap.add_argument("--soak-watchdog", type=int, default=1000, metavar="PERIODS",
                    help="bus.watchdog_periods of both processes in the soak (default 1000: a soak "
                         "measures crashes, memory, overrun accounting and the log, and must ride out "
                         "this kind of machine's >50 ms stalls)")
    ap.add_argument("--merge", nargs="+", type=Path, metavar="JSON",
                    help="only merge the reliability.json of earlier runs into --out")
    ap.add_argument("--soak-json", type=Path, help="with --merge: a soak.json to include")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.merge:
        merge(out, args.merge, args.soak_json)
        return 0
    out.mkdir(parents=True, exist_ok=True)
    suite = Suite(out, args.quick)
    only = set(args.only or ["clean", "loss", "dup", "corrupt", "silence", "kill", "config", "hostile"])
    t0 = time.time()
    soak = None
    if not args.soak_only:
        if only - {"config"}:
            suite.clean_runs()
        steps = [("loss", suite.loss), ("dup", suite.dup_reorder), ("corrupt", suite.corruption),
                 ("silence", suite.silence), ("kill", suite.kill_emulator), ("kill", suite.kill_controller),
                 ("config", suite.config_matrix), ("hostile", suite.hostile_bus),
                 ("hostile-memory", lambda: suite.flood_memory(30.0)), ("hostile-sender", suite.foreign_sender)]
        for key, fn in steps:
            if key in only:
                fn()
    if args.soak or args.soak_only:
        soak = suite.soak(args.soak or 600.0, args.soak_watchdog)
        print(json.dumps({k: v for k, v in soak.items() if k != "rss_samples"}, indent=1, default=str))
    meta = {"command": "python -m fjr_rt.reliability " + " ".join(argv if argv is not None else sys.argv[1:]),
            "date": time.strftime("%Y-%m-%d %H:%M"), "host": os.uname().nodename, "cpus": os.cpu_count(),
            "load": " ".join(f"{x:.1f}" for x in os.getloadavg()), "elapsed_s": round(time.time() - t0, 1)}
    (out / "reliability.md").write_text(markdown(suite.rows, meta, soak))
    (out / "reliability.json").write_text(json.dumps({"meta": meta, "rows": [asdict(r) for r in suite.rows],
                                                      "soak": soak}, indent=1, default=str) + "\n")
    print(f"wrote {out / 'reliability.md'} and {out / 'reliability.json'} in {meta['elapsed_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
