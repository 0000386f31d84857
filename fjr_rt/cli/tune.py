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
    return ap


def _interrupt_on_signals() -> None:
    """SIGTERM, and SIGINT even when the shell started us with it ignored (``cmd &``), stop the
    study like Ctrl-C: the finished trials stay on disk and the reports are written."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
    if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, None):
        signal.signal(signal.SIGINT, signal.default_int_handler)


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
            ALGORITHMS, DaskObjective, LocalObjective, Study, StudyError, load_results,
            study_config,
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
                objective = DaskObjective(cfg, args.cluster)
            except ImportError as exc:
                return _err(str(exc))
            where = f"dask scheduler {args.cluster}"
        else:
            objective = LocalObjective(cfg, args.workers)
            where = f"{objective.threads} numba thread(s)"
            if objective.requested > objective.threads:
                where += f" (asked for {objective.requested}; this machine has {objective.threads})"
        print(f"fjr-tune: {', '.join(a.upper() for a in algos)} x {settings.trials} trials, "
              f"seed {settings.seed}, horizon {cfg.simulation.duration:g} s, "
              f"{settings.pso.particles} particles x {settings.pso.iterations} iterations, "
              f"on {where}; out {out}", file=sys.stderr)

        _interrupt_on_signals()
        interrupted = False
        try:
            with objective:
                study.run(objective, progress, command=command)
        except KeyboardInterrupt:
            interrupted = True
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
        return 0

    return run_cli("fjr-tune", body, out=lambda: Path(args.out))


if __name__ == "__main__":
    sys.exit(main())
