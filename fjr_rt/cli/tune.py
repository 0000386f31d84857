"""fjr-tune: PSO / GA tuning of the outer-loop gains (kp, kd, ki): Table 2, Figs. 7-8.

Tunes on the nominal plant (case 2 configuration) by minimizing CF of docs/model.md §5
over the horizon (20 s), `--trials` independent times per algorithm. Writes, in
--out: results.json (after every trial), table2.md, fig7_convergence.png,
fig8_gains.png and best_gains.yaml (usable as `fjr-sim --case 2 --gains FILE`).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import threading
from pathlib import Path

from .common import EXIT_CONFIG, Parser, check_out_dir, ranged, run_cli


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="fjr-tune", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Defaults of the optimizer constants: configs/tuning.yaml (the paper's values). "
               "Same --seed => same results whatever --workers or --cluster.")
    ap.add_argument("--algo", choices=("pso", "ga", "both"), default="both",
                    help="algorithm(s) to run (default both)")
    ap.add_argument("--trials", type=ranged("[1, 1e4]", True), help="trials per algorithm, 1..10000 (config: 20)")
    ap.add_argument("--seed", type=ranged("[0, 1e18]", True),
                    help="study seed, 0..1e18; trial seeds are derived from it (config: 1)")
    ap.add_argument("--workers", type=ranged("[1, 1024]", True),
                    help="numba threads evaluating the swarm (default: all cores; 1 = serial)")
    ap.add_argument("--iterations", type=ranged("[1, 1e5]", True),
                    help="PSO iterations and GA generations, 1..100000 (config: 100)")
    ap.add_argument("--particles", type=ranged("[1, 1000]", True),
                    help="PSO swarm size and GA population, 1..1000 (the GA needs >= 2; config: 20)")
    ap.add_argument("--horizon", type=ranged("(0, 1e5]"),
                    help="CF horizon in seconds, in (0, 1e5], for quick runs (default: simulation.duration, 20 s)")
    ap.add_argument("--config", help="YAML overlay (tuning: section, plant/controller/simulation)")
    ap.add_argument("--out", default="runs/tune", help="output directory (default runs/tune)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the study in --out: skip its finished trials (settings must match)")
    ap.add_argument("--force", action="store_true",
                    help="start over even if --out holds finished trials")
    ap.add_argument("--cluster", metavar="ADDRESS",
                    help="evaluate on a dask.distributed scheduler (e.g. tcp://host:8786); "
                         "needs the 'cluster' extra")
    ap.add_argument("--report-only", action="store_true",
                    help="rebuild table2.md, figures and best_gains.yaml from results.json in --out")
    ap.add_argument("--quiet", action="store_true", help="no progress display")
    ap.add_argument("--sequential", action="store_true",
                    help="one trial after the other (default with the paper cost on this machine: "
                         "all trials side by side, their populations evaluated as one batch; the "
                         "same results, ~2x faster on 2 cores)")
    ap.add_argument("--no-bus-check", action="store_true",
                    help="skip the final lock-step HIL run of the best gains (default: run it over the "
                         "tuning horizon and require it to equal the offline run bit for bit)")
    ap.add_argument("--bus-config", action="append", default=[], metavar="FILE",
                    help="extra overlay for both HIL processes of the bus check (e.g. "
                         "configs/bus/tolerant.yaml on a loaded host); repeatable")
    ap.add_argument("--realtime-check", action="store_true",
                    help="after the lock-step check, also run the best gains in a real-time HIL run "
                         "and report its CF beside the offline CF")
    return ap


def bus_check(config: str | None, gains: Path, duration: float, out: Path, realtime: bool,
              bus_configs: list[str] | tuple = ()) -> int:
    """Run the best gains on the bus: lock-step (must equal the offline run bit for bit), then
    optionally real-time. Prints one line per run; returns 0, or 1 if the lock-step run differs."""
    import dataclasses

    from ..config import load_config
    from ..hil import compare_with_offline, run_hil
    from ..sim import simulate

    cfg = load_config(config, *bus_configs, gains, case=2)
    cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=duration))
    tr = simulate(cfg)
    extra = [a for c in ([config] if config else []) + list(bus_configs) for a in ("--config", str(c))]
    res = run_hil(2, "lockstep", out / "hil-lockstep", duration, extra_args=extra,
                  controller_args=["--gains", str(gains)], quiet=True)
    if not res.ok:
        print(f"fjr-tune: bus check: lock-step HIL run failed (controller exit {res.controller_status}, "
              f"emulator exit {res.emulator_status}); record in {res.out}", file=sys.stderr)
        return 1
    n, dth, du, dTh = compare_with_offline(res.out, tr)
    same = dth == du == dTh == 0 and n == len(tr.data)
    print(f"bus check, lock-step HIL ({' '.join(res.bus_args[:4])}): {n} cycles, offline CF {tr.cost!r}; "
          f"max |dtheta| {dth:.3g} rad, max |du| {du:.3g} V -> "
          + ("bit for bit" if same else "DIFFERS from the offline run"))
    if not same:
        return 1
    cf_ls = res.controller.get("metrics", {}).get("cost")
    if realtime:
        rt = run_hil(2, "realtime", out / "hil-realtime", duration, extra_args=extra,
                     controller_args=["--gains", str(gains)], quiet=True)
        m = rt.controller.get("metrics", {})
        cf = m.get("cost")
        if rt.ok and cf is not None:
            print(f"bus check, real-time HIL: CF {cf:.6g} from the measured angles (lock-step, same "
                  f"definition: {cf_ls:.6g}; offline {tr.cost:.6g}; real-time vs offline "
                  f"{100 * (cf / tr.cost - 1):+.1f} %); record in {rt.out}")
        else:
            print(f"fjr-tune: bus check: real-time HIL run did not complete (controller exit "
                  f"{rt.controller_status}); record in {rt.out}", file=sys.stderr)
            return 1
    return 0


#: how long SIGTERM waits for the graceful stop (reports written) before the process exits
SIGTERM_GRACE = 0.05  # s


def _interrupt_on_signals(study) -> threading.Event:
    """SIGTERM, and SIGINT even when the shell started us with it ignored (``cmd &``), stop the
    study like Ctrl-C: the finished trials stay on disk and the reports are written.

    A signal is handled only between Python bytecodes, i.e. after the evaluation batch in
    progress (seconds for long horizons). So a watcher thread (the compiled kernels release the
    GIL) gives SIGTERM SIGTERM_GRACE s to reach the graceful path; past that the process exits
    at once: every finished trial is already in results.json (rewritten atomically after each
    trial), the reports can be rebuilt with --report-only. Returns the event the graceful path
    sets."""
    import os
    import signal
    import threading

    graceful = threading.Event()

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
    if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, None):
        signal.signal(signal.SIGINT, signal.default_int_handler)
    r, w = os.pipe()
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)

    def watch() -> None:
        while True:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if int(signal.SIGTERM) in data and not graceful.wait(SIGTERM_GRACE):
                print(f"fjr-tune: SIGTERM during an evaluation: stopped; {len(study.trials)} finished "
                      f"trial(s) kept in {study.results_path} (reports: the same command with "
                      "--report-only; continue: --resume)", file=sys.stderr, flush=True)
                os._exit(130)

    threading.Thread(target=watch, name="fjr-tune-sigterm", daemon=True).start()
    return graceful


def _err(msg: str) -> int:
    print(f"fjr-tune: error: {msg}", file=sys.stderr)
    return EXIT_CONFIG


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.resume and args.force:
        return _err("--resume and --force exclude each other")
    command = "fjr-tune " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))

    def body() -> int:
        from ..tuning.report import table2_markdown, write_reports
        from ..tuning.study import (
            ALGORITHMS, Study, StudyError, load_results, make_objective, study_config,
        )

        out = Path(args.out)
        try:
            if args.report_only:
                doc = load_results(out / "results.json")
                paths = write_reports(doc, out)
                print(table2_markdown(doc["trials"], horizon=doc["horizon_s"],
                                      command=doc.get("command"), settings=doc["settings"]))
                print("wrote " + ", ".join(str(p) for p in paths))
                return 0

            algos = ALGORITHMS if args.algo == "both" else (args.algo,)
            cfg, settings = study_config(
                args.config, horizon=args.horizon, trials=args.trials, seed=args.seed,
                particles=args.particles, iterations=args.iterations, algos=algos)
            check_out_dir(out)
            study = Study(cfg, settings, out, algos, command=command)
            kept = study.load(args.resume, force=args.force)
        except (StudyError, FileNotFoundError) as exc:
            return _err(str(exc))

        if args.resume:
            print(f"fjr-tune: resuming {study.results_path}: {kept} finished trial(s) kept, "
                  f"{len(study.plan())} to run", file=sys.stderr)

        from ..tuning.progress import Progress

        progress = None if args.quiet else Progress()
        if progress is not None:
            progress.set_trial_counts({a: settings.trials for a in algos})

        if args.cluster:
            try:
                objective = make_objective(cfg, settings, cluster=args.cluster)
            except ImportError as exc:
                return _err(str(exc))
            where = f"dask scheduler {args.cluster}"
        else:
            objective = make_objective(cfg, settings, args.workers)
            where = f"{objective.threads} numba thread(s)"
            if objective.requested > objective.threads:
                where += f" (asked for {objective.requested}; this machine has {objective.threads})"
        print(f"fjr-tune: {', '.join(a.upper() for a in algos)} x {settings.trials} trials, "
              f"seed {settings.seed}, horizon {cfg.simulation.duration:g} s, "
              f"{settings.pso.particles} particles x {settings.pso.iterations} iterations, "
              f"cost {settings.cost}"
              + (f" ({settings.robust.scenarios} scenarios)" if settings.cost == "robust" else "")
              + ", "
              f"on {where}; out {out}", file=sys.stderr)

        graceful = _interrupt_on_signals(study)
        interrupted = False
        try:
            with objective:
                study.run(objective, progress, command=command,
                          concurrent=not (args.sequential or args.cluster))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            graceful.set()  # from here on every signal takes the graceful path
        doc = study.document()
        paths = write_reports(doc, out) if doc["trials"] else []
        if interrupted:
            print(f"fjr-tune: interrupted; {len(doc['trials'])} finished trial(s) kept in "
                  f"{study.results_path}; continue with the same command plus --resume",
                  file=sys.stderr)
            return 130
        print(table2_markdown(doc["trials"], horizon=doc["horizon_s"], command=command,
                              settings=doc["settings"]))
        print(f"study wall time this session: {study.session_wall:.1f} s")
        print("wrote " + ", ".join(str(p) for p in [study.results_path, *paths]))
        best = out / "best_gains.yaml"
        if not args.no_bus_check and best.exists():
            return bus_check(args.config, best, cfg.simulation.duration, out, args.realtime_check,
                             args.bus_config)
        return 0

    return run_cli("fjr-tune", body, out=lambda: Path(args.out))


if __name__ == "__main__":
    sys.exit(main())
