"""A small mutation tester for the numeric cores (``make mutate``; not part of CI).

Off-the-shelf tools re-run the suite per mutant; here the mutants live in numba kernels, and
a re-compiled kernel per mutant would cost minutes. So the targeted tests run with
``NUMBA_DISABLE_JIT=1`` (the kernels as plain Python: the same code, only slower, which the
unit-level tests do not mind), in a forked child of a process that has already imported
numpy, scipy, numba, cantools and pytest, against a mutated *copy* of the source.

Mutation operators (AST, one at a time, inside the listed functions): arithmetic (+ -, * /,
** *), augmented assignment, comparison (< <=, > >=, == !=, is / is not, in / not in),
boolean (and or, True False), unary minus dropped, ``not`` dropped, an ``if``/``while``
condition negated, numeric constants (0 -> 1, 1 -> 0, n -> n + 1).

    python tools/mutate.py [--only NAME ...] [--index I ...] [--out runs/mutate] [--list]

``--only`` picks modules by name (one module: ``--only plant``); ``--index`` re-runs only the
mutants with those indices (the ``#I`` of the log and ``index`` in mutants.json; with one
``--only`` module), e.g. to show that a new test kills a survivor.

Writes ``OUT/mutants.json`` (every mutant and its fate) and ``OUT/summary.md`` (score per
module, the survivors). Known equivalent mutants (listed in EQUIVALENT with the reason) are
reported, not counted.
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Target:
    name: str
    path: str
    functions: tuple[str, ...]  # empty: every function of the module
    tests: tuple[str, ...]  # pytest arguments
    compiled: bool = False  # run the tests with the JIT on (code that only exists compiled)


TARGETS = (
    Target("control laws", "fjr_rt/controller.py",
           ("_saturate", "_filtered_error_rate", "_outer_pid", "_outer_ff", "_deflection_of",
            "gravity_deflection_lane",
            "_inner_error", "_store_strengths", "_end_period", "_afc_lanes", "_afc_ff_lanes", "_cascade_pd_lanes",
            "_fbl_lane", "controller_step_lanes", "controller_step_inplace",
            "gravity_deflection", "controller_step", "theta_norm", "lowpass_coefficient", "trajectory"),
           ("tests/test_laws.py", "tests/test_afc_ff.py", "tests/test_closed_loop.py", "-k",
            "not stiff_reference and not kernel_plant_reproduces and not lockstep")),
    Target("fuzzy system", "fjr_rt/fuzzy.py", (),
           ("tests/test_laws.py", "tests/test_fuzzy.py", "-k", "afc or spot or closed_form or transposed or 3_iA")),
    # compiled: the bit casts are numba intrinsics (LLVM code generation), which plain Python
    # replaces by a struct fallback; each mutant re-compiles exp (a few seconds)
    Target("exponential", "plant_emulator/elementary.py", (), ("tests/test_elementary.py",), compiled=True),
    Target("plant derivative", "plant_emulator/dynamics.py",
           ("pulse_of", "voltage_pulse", "motor_voltage", "_drive", "_motor_voltage_lanes", "derivatives_lane",
            "derivatives"),
           ("tests/test_plant.py", "-k", "kernel_rhs_equals_reference or kernel_voltage")),
    Target("E2E check", "fjr_rt/protocol/e2e.py", (), ("tests/test_protocol_e2e.py",)),
    Target("codec", "fjr_rt/protocol/codec.py", ("_raw_bounds", "_layout", "to_physical", "is_integer", "mask"),
           ("tests/test_protocol_codec.py", "-k", "equals_cantools or raw_bounds or clamps or out_of_range "
            "or bit_identical or rows_match or widest")),
    Target("PSO operators", "fjr_rt/tuning/pso.py",
           ("_apply_boundary", "_check_iter", "inertia_weight", "acceleration_coefficients"),
           ("tests/test_optimizers.py", "-k", "boundary or inertia or acceleration or schedule or reference_implementation "
            "or reflect or never_leave or on_the_walls")),
    Target("GA operators", "fjr_rt/tuning/ga.py",
           ("_tournament", "_sbx", "_blend", "_polynomial_mutation", "_gaussian_mutation"),
           ("tests/test_optimizers.py", "-k",
            "ga_next or ga_positions or ga_other or ga_sphere or same_seed or ga_tournament or sbx or scalar")),
)

#: (module path, source line, description) -> why the mutant cannot change behaviour; a 4th item,
#: the column (as in the report), names one of several same-looking mutants of a line
_KNOT = "the two branches agree at the knot, exactly in float64 (the membership is continuous there)"
_CLAMP = ("the walk stops one or two counts past the bit range at most, and the return clamps to the "
          "bit range (max(lo, lo_bits) / min(hi, hi_bits)): the same bounds")
_TIE = "at the tie the limit assigns the value the variable already has"
_WALK_LO = "while (lo - 1) * scale + offset >= minimum and lo - 1 >= lo_bits:"
_WALK_HI = "while (hi + 1) * scale + offset <= maximum and hi + 1 <= hi_bits:"
_K1_SPLIT = "k1 = ((k * 0.5 - 0.25) + _ROUND) - _ROUND  # floor(k / 2): k / 2 is integral or half-integral"
_SPLIT = ("any split k = k1 + k2 with 2^k1, 2^k2 and y 2^k1 normal gives the same float: y 2^k1 is exact "
          "and the second product is the one correctly rounded y 2^k; for k in [-1075, 1024] the mutated "
          "split stays in [-539, 513] (and the rounding never meets a tie: k / 2 -+ 0.25 or 1.25 ends "
          "in .25 or .75)")
_SAME_REF = "same = same & (theta_d[0, lane] == theta_d[0, 0]) & (theta_d[1, lane] == theta_d[1, 0])"
_PER_LANE = ("afc_ff's gravity deflection then always takes the per-lane path, which computes the same "
             "cosines of the same reference bit for bit (the shared path is only a shortcut)")
_SAME_ONLY = ("the mutated test is true only when every lane has the same reference: the shared path is still "
              "taken only when it is right, and otherwise the per-lane path, which computes the same cosines "
              "bit for bit")
_SELF = " (lane 0 compares with itself: False)"
#: the drive's same-pulse test, one physical line per parameter (continued lines)
_SAME_PULSE = ("same = same & (p[P_PULSE_AMP, lane] == p[P_PULSE_AMP, 0]) \\",
               "& (p[P_PULSE_DELAY, lane] == p[P_PULSE_DELAY, 0]) \\",
               "& (p[P_PULSE_PERIOD, lane] == p[P_PULSE_PERIOD, 0]) \\",
               "& (p[P_PULSE_WIDTH, lane] == p[P_PULSE_WIDTH, 0])")
_PULSE_PER_LANE = ("the drive then always computes one pulse per lane, the same numbers as the shared pulse "
                   "bit for bit (the shared path is only a shortcut)")
EQUIVALENT: dict[tuple[str, ...], str] = {
    ("fjr_rt/controller.py", "u = umax if u > umax else u", "> -> >="): "at u == umax both branches give umax",
    ("fjr_rt/controller.py", "return -umax if u < -umax else u", "< -> <="): "at u == -umax both branches give -umax",
    ("fjr_rt/controller.py", "grow = (cp[C_ANTI_WINDUP, lane] == 0.0) | (sat == 0.0) | (sat * err < 0.0)", "< -> <="):
        "at E == 0 the integrator adds ts * 0 = 0 either way (its sum is never -0.0)",
    ("fjr_rt/controller.py", "u_limited = hi if u_fuzzy > hi else (lo if u_fuzzy < lo else u_fuzzy)", "> -> >="):
        _TIE + " (u = u_prev + du_max)",
    ("fjr_rt/controller.py", "u_limited = hi if u_fuzzy > hi else (lo if u_fuzzy < lo else u_fuzzy)", "< -> <="):
        _TIE + " (u = u_prev - du_max)",
    ("fjr_rt/controller.py", "diag[j, D_XI + 0, lane] = xi[0]", "+ -> -"): "D_XI - 0 is D_XI + 0: the same slot",
    ("fjr_rt/controller.py", "same = True", "True -> False"): _PER_LANE,
    ("fjr_rt/controller.py", _SAME_REF, "== -> !=", 23): _PER_LANE + " (lane 0 compares with itself: False)",
    ("fjr_rt/controller.py", _SAME_REF, "== -> !=", 61): _PER_LANE + " (lane 0 compares with itself: False)",
    ("fjr_rt/controller.py", _SAME_REF, "0 -> 1", 51): _SAME_ONLY + " (theta_d[0, lane] == theta_d[1, 0] for all lanes, "
        "with theta_d[1, lane] == theta_d[1, 0]: every entry equal)",
    ("fjr_rt/controller.py", _SAME_REF, "1 -> 0", 89): _SAME_ONLY + " (theta_d[1, lane] == theta_d[0, 0] for all lanes, "
        "with theta_d[0, lane] == theta_d[0, 0]: every entry equal)",
    ("plant_emulator/dynamics.py", "same = True", "True -> False"): _PULSE_PER_LANE,
    ("plant_emulator/dynamics.py", _SAME_PULSE[0], "== -> !=", 23): _PULSE_PER_LANE + _SELF,
    ("plant_emulator/dynamics.py", _SAME_PULSE[1], "== -> !="): _PULSE_PER_LANE + _SELF,
    ("plant_emulator/dynamics.py", _SAME_PULSE[2], "== -> !="): _PULSE_PER_LANE + _SELF,
    ("plant_emulator/dynamics.py", _SAME_PULSE[3], "== -> !="): _PULSE_PER_LANE + _SELF,
    ("fjr_rt/fuzzy.py", "return 1.0 if x <= -1.0 else r", "<= -> <"): _KNOT + " (1 - 2 (x + 1)^2 = 1 at x = -1)",
    ("fjr_rt/fuzzy.py", "r = 1.0 - 2.0 * (x + 1.0) ** 2 if x <= -0.5 else r", "<= -> <"): _KNOT + " (0.5 either way at x = -0.5)",
    ("fjr_rt/fuzzy.py", "r = 2.0 * x * x if x <= 0.0 else 0.0", "<= -> <"): _KNOT + " (2 x^2 = 0 at x = +-0)",
    ("fjr_rt/fuzzy.py", "return 0.0 if (x <= 0.0 or x != x) else r", "<= -> <"): _KNOT + " (r = 2 x^2 = 0 at x = +-0)",
    ("fjr_rt/fuzzy.py", "r = 2.0 * x * x if x <= 0.5 else r", "<= -> <"): _KNOT + " (0.5 either way at x = 0.5)",
    ("fjr_rt/fuzzy.py", "r = 1.0 - 2.0 * (x - 1.0) ** 2 if x <= 1.0 else 1.0", "<= -> <"):
        _KNOT + " (1 - 2 (x - 1)^2 = 1 at x = 1)",
    ("plant_emulator/dynamics.py", "u = umax if u > umax else u", "> -> >="): "at u == umax both branches give umax",
    ("plant_emulator/dynamics.py", "u = -umax if u < -umax else u", "< -> <="): "at u == -umax both branches give -umax",
    ("fjr_rt/protocol/codec.py", "while lo * scale + offset < minimum:", "< -> <="):
        "one step too far up is walked back by the next loop (down to the smallest raw value inside)",
    ("fjr_rt/protocol/codec.py", "while hi * scale + offset > maximum:", "> -> >="):
        "one step too far down is walked back by the next loop (up to the largest raw value inside)",
    ("fjr_rt/protocol/codec.py", _WALK_LO, "- -> +", 51): _CLAMP + " (lo + 1 >= lo_bits)",
    ("fjr_rt/protocol/codec.py", _WALK_LO, "1 -> 0", 56): _CLAMP + " (lo - 0 >= lo_bits)",
    ("fjr_rt/protocol/codec.py", _WALK_HI, "+ -> -", 51): _CLAMP + " (hi - 1 <= hi_bits)",
    ("fjr_rt/protocol/codec.py", _WALK_HI, "1 -> 0", 56): _CLAMP + " (hi + 0 <= hi_bits)",
    ("fjr_rt/protocol/codec.py", "return self.scale == 1 and self.offset == 0", "1 -> 0"):
        "cantools gives scale 1 / offset 0 as the ints 1 and 0, so to_physical's raw * 1 + 0 is the same int; "
        "the encoder's v / 1 and floor(v + 0.5) are exact below 2^53, and the E2E layout (crc 0|8, counter "
        "8|4, DLC 8) leaves at most 52 data bits, the value clamped to them first "
        "(test_widest_integer_signals_are_exact_like_cantools)",
    ("plant_emulator/elementary.py", "xc = x if ok else 0.0", "0.0 -> 1.0"):
        "xc only matters when ok: otherwise the last select replaces the result (exp(1) is finite, "
        "no float64 exception is raised or observed in numba)",
    ("plant_emulator/elementary.py", _K1_SPLIT, "- -> +", 11): _SPLIT + " (k1 = ceil(k / 2))",
    ("plant_emulator/elementary.py", _K1_SPLIT, "0.25 -> 1.25"): _SPLIT + " (k1 = floor(k / 2) - 1)",
    ("plant_emulator/elementary.py", 'e = e if ok else (float("inf") if x > _OVERFLOW else 0.0)', "> -> >="):
        "the inner select is reached only when not ok, that is x < _UNDERFLOW, x > _OVERFLOW or NaN: "
        "never at x == _OVERFLOW (test_the_exact_edges_of_the_finite_range checks that edge)",
    ("fjr_rt/tuning/pso.py", "out = (x < lb) | (x > ub)  # components on or inside the walls are untouched", "< -> <="):
        "reflect of a component on the lower wall: k = 0, y = 0, so x stays lb and v is kept",
    ("fjr_rt/tuning/ga.py", "do_pair = gen.random(n) < prob", "< -> <="):
        "differs only when a uniform draw equals prob exactly (probability 2^-53 per pair)",
    ("fjr_rt/tuning/ga.py", "do_var = gen.random((n, d)) < var_prob", "< -> <="):
        "differs only when a uniform draw equals var_prob exactly (probability 2^-53)",
    ("fjr_rt/tuning/ga.py", "swap = gen.random((n, d)) < 0.5", "< -> <="):
        "differs only when a uniform draw is exactly 0.5 (probability 2^-53)",
    ("fjr_rt/tuning/ga.py", "return np.where(u <= 1.0 / alpha, ua ** e1, (1.0 / (2.0 - ua)) ** e1)", "<= -> <"):
        "differs only when a uniform draw equals 1 / alpha exactly (probability ~2^-53), where both "
        "branches are 1 (u alpha = 1)",
    ("fjr_rt/tuning/ga.py", "mask = gen.random((n, d)) < prob", "< -> <="):
        "differs only when a uniform draw equals prob exactly (probability 2^-53)",
    ("fjr_rt/tuning/ga.py", "lo = u < 0.5", "< -> <="):
        "differs only when a uniform draw is exactly 0.5 (probability 2^-53), where both branches give dq = 0",
}


# ---- mutants ---------------------------------------------------------------------------------
BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult,
         ast.FloorDiv: ast.Div, ast.Mod: ast.FloorDiv, ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd,
         ast.BitXor: ast.BitOr, ast.LShift: ast.RShift, ast.RShift: ast.LShift}
CMPOP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
         ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.FloorDiv: "//",
          ast.Mod: "%", ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^", ast.LShift: "<<",
          ast.RShift: ">>", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
          ast.NotEq: "!=", ast.Is: "is", ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in",
          ast.And: "and", ast.Or: "or"}


@dataclass
class Mutant:
    module: str
    path: str
    index: int
    line: int
    col: int
    description: str
    source_line: str = ""
    status: str = "pending"  # killed | survived | timeout | equivalent
    seconds: float = 0.0
    reason: str = ""
    killed_by: str = ""  # the first failing test


def _in_functions(tree: ast.Module, names: tuple[str, ...]):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and (not names or node.name in names):
            yield node


def _docstrings(tree: ast.Module) -> set[int]:
    """ids of the nodes never mutated: docstrings and annotations (strings at run time here)."""
    out = set()
    for node in ast.walk(tree):
        ann = []
        if isinstance(node, ast.arg) and node.annotation is not None:
            ann.append(node.annotation)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns is not None:
            ann.append(node.returns)
        if isinstance(node, ast.AnnAssign):
            ann.append(node.annotation)
        for a in ann:
            out |= {id(n) for n in ast.walk(a)}
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.Module, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def sites(tree: ast.Module, functions: tuple[str, ...]):
    """(node, kind, description, apply(node) -> undo) for every mutation site."""
    skip = _docstrings(tree)
    seen: set[int] = set()
    for fn in _in_functions(tree, functions):
        for node in ast.walk(fn):
            if id(node) in seen or id(node) in skip:
                continue
            seen.add(id(node))
            if isinstance(node, (ast.BinOp, ast.AugAssign)) and type(node.op) in BINOP:
                new = BINOP[type(node.op)]
                yield node, f"{SYMBOL[type(node.op)]} -> {SYMBOL[new]}", _swap_attr(node, "op", new())
            elif isinstance(node, ast.Compare):
                for i, op in enumerate(node.ops):
                    if type(op) in CMPOP:
                        new = CMPOP[type(op)]
                        yield node, f"{SYMBOL[type(op)]} -> {SYMBOL[new]}", _swap_item(node.ops, i, new())
            elif isinstance(node, ast.BoolOp):
                new = ast.Or if isinstance(node.op, ast.And) else ast.And
                yield node, f"{SYMBOL[type(node.op)]} -> {SYMBOL[new]}", _swap_attr(node, "op", new())
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Not)):
                what = "-x -> x" if isinstance(node.op, ast.USub) else "not x -> x"
                yield node, what, ("unary", node)
            elif isinstance(node, (ast.If, ast.While)):
                yield node, "condition negated", ("negate", node)
            elif isinstance(node, ast.Constant) and id(node) not in skip:
                v = node.value
                if isinstance(v, bool):
                    yield node, f"{v} -> {not v}", _swap_attr(node, "value", not v)
                elif isinstance(v, (int, float)):
                    new_v = type(v)(1) if v == 0 else (type(v)(0) if v == 1 else v + 1)
                    yield node, f"{v!r} -> {new_v!r}", _swap_attr(node, "value", new_v)


def _swap_attr(node, attr, value):
    return ("attr", node, attr, value)


def _swap_item(seq, i, value):
    return ("item", seq, i, value)


class _Replace(ast.NodeTransformer):
    """Replace one node (by identity) with another."""

    def __init__(self, target, replacement):
        self.target, self.replacement = target, replacement

    def generic_visit(self, node):
        for fname, old in ast.iter_fields(node):
            if isinstance(old, list):
                for i, item in enumerate(old):
                    if item is self.target:
                        old[i] = self.replacement
                    elif isinstance(item, ast.AST):
                        self.generic_visit(item)
            elif old is self.target:
                setattr(node, fname, self.replacement)
            elif isinstance(old, ast.AST):
                self.generic_visit(old)
        return node


def mutated_source(tree: ast.Module, action) -> str:
    t = copy.deepcopy(tree)
    # find the node in the copy by walking both trees in the same order
    pairs = dict(zip(map(id, ast.walk(tree)), ast.walk(t)))
    kind = action[0]
    if kind == "attr":
        _, node, attr, value = action
        setattr(pairs[id(node)], attr, value)
    elif kind == "item":
        _, seq, i, value = action
        owner = next(n for n in ast.walk(tree) if isinstance(n, ast.Compare) and n.ops is seq)
        pairs[id(owner)].ops[i] = value
    elif kind == "unary":
        node = pairs[id(action[1])]
        _Replace(node, node.operand).visit(t)
    elif kind == "negate":
        node = pairs[id(action[1])]
        node.test = ast.UnaryOp(op=ast.Not(), operand=node.test)
    return ast.unparse(ast.fix_missing_locations(t))


# ---- running ---------------------------------------------------------------------------------
class _FirstFailure:
    """pytest plugin: the node id of the first failing test."""

    def __init__(self) -> None:
        self.nodeid = ""

    def pytest_runtest_logreport(self, report) -> None:
        if report.failed and not self.nodeid:
            self.nodeid = report.nodeid


def run_child(copy_root: Path, tests: tuple[str, ...], timeout: float,
              compiled: bool = False) -> tuple[str, float, str]:
    """Fork; in the child import the (mutated) copy and run pytest, with the JIT off unless
    ``compiled`` (then into a numba cache inside the copy).
    ('killed' | 'survived' | 'timeout', seconds, the first failing test or '')."""
    t0 = time.perf_counter()
    note = copy_root / ".first-failure"
    note.unlink(missing_ok=True)
    pid = os.fork()
    if pid == 0:  # child
        try:
            os.chdir(copy_root)
            if compiled:
                import numba

                numba.config.DISABLE_JIT = False
                os.environ.pop("NUMBA_DISABLE_JIT", None)
                os.environ["NUMBA_CACHE_DIR"] = str(copy_root / ".numba-cache")
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            import pytest

            first = _FirstFailure()
            code = pytest.main(["-x", "-q", "-p", "no:cacheprovider", "--no-header", "-o", "addopts=",
                                "-p", "no:randomly", *tests], plugins=[first])
            note.write_text(first.nodeid)
            os._exit(int(code))
        except BaseException:  # noqa: BLE001
            os._exit(99)
    end = time.monotonic() + timeout
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                by = note.read_text() if note.exists() else ""
                return ("survived" if code == 0 else "killed"), time.perf_counter() - t0, by
            if time.monotonic() > end:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return "timeout", time.perf_counter() - t0, ""
            time.sleep(0.01)
    except BaseException:  # Ctrl-C or kill -TERM: the child goes with us
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise


def _terminate(signum, frame):
    """kill -TERM (a background run ignores Ctrl-C): stop like Ctrl-C, removing the copy."""
    raise SystemExit(128 + signum)


def make_copy() -> Path:
    root = Path(tempfile.mkdtemp(prefix="fjr-mutate-"))
    for d in ("fjr_rt", "plant_emulator", "tests", "configs"):
        shutil.copytree(REPO / d, root / d, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for f in ("pyproject.toml",):
        shutil.copy2(REPO / f, root / f)
    return root


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", help="target names (substrings), e.g. 'control' 'GA'")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "mutate")
    ap.add_argument("--index", nargs="*", type=int, help="only these mutant indices (of the one --only module)")
    ap.add_argument("--list", action="store_true", help="only list the mutants")
    ap.add_argument("--timeout-factor", type=float, default=5.0)
    args = ap.parse_args(argv)
    os.environ["NUMBA_DISABLE_JIT"] = "1"
    signal.signal(signal.SIGTERM, _terminate)
    sys.dont_write_bytecode = True  # every mutant is imported from source
    targets = [t for t in TARGETS if not args.only or any(o.lower() in t.name.lower() for o in args.only)]
    if not targets:
        ap.error(f"--only {' '.join(args.only)}: no such module (modules: {', '.join(t.name for t in TARGETS)})")
    if args.index and len(targets) != 1:
        ap.error("--index needs exactly one module (--only NAME)")
    root = make_copy()
    sys.path.insert(0, str(root))
    sys.path.insert(0, str(root / "tests"))
    import numba  # noqa: F401  (heavy imports once, shared by every forked child)
    import numpy  # noqa: F401
    import pytest  # noqa: F401
    import scipy.integrate  # noqa: F401
    try:
        import cantools  # noqa: F401
        import hypothesis  # noqa: F401
    except ImportError:
        pass
    args.out.mkdir(parents=True, exist_ok=True)
    results: list[Mutant] = []
    wall: dict[str, float] = {}
    t_all = time.perf_counter()
    try:
        for target in targets:
            t_target = time.perf_counter()
            src_path = root / target.path
            original = src_path.read_text()
            tree = ast.parse(original)
            lines = original.splitlines()
            status, base, _ = run_child(root, target.tests, 600.0, target.compiled)
            if status != "survived":
                print(f"{target.name}: the tests fail on the unmutated source; skipped", flush=True)
                continue
            timeout = max(20.0, args.timeout_factor * base)
            plain = ast.unparse(tree)
            muts = list(sites(tree, target.functions))
            print(f"{target.name}: {len(muts)} mutants, tests {base:.1f} s each", flush=True)
            for i, (node, desc, action) in enumerate(muts):
                if args.index and i not in args.index:
                    continue
                m = Mutant(target.name, target.path, i, node.lineno, node.col_offset, desc,
                           lines[node.lineno - 1].strip())
                key = (target.path, m.source_line, desc)
                text = mutated_source(tree, action)
                reason = EQUIVALENT.get((*key, node.col_offset)) or EQUIVALENT.get(key)
                if reason:
                    m.status, m.reason = "equivalent", reason
                elif text == plain:
                    m.status, m.reason = "equivalent", "same source after the mutation"
                elif not args.list:
                    src_path.write_text(text)
                    try:
                        m.status, m.seconds, m.killed_by = run_child(root, target.tests, timeout, target.compiled)
                    finally:
                        src_path.write_text(original)
                results.append(m)
                if m.status == "survived" or args.index:
                    by = f"   <- {m.killed_by}" if m.killed_by else ""
                    print(f"  {m.status.upper()} #{i} {target.path}:{m.line}:{m.col} {desc}   | {m.source_line}{by}",
                          flush=True)
            done = [m for m in results if m.module == target.name]
            k = sum(m.status in ("killed", "timeout") for m in done)
            n = sum(m.status in ("killed", "timeout", "survived") for m in done)
            wall[target.name] = time.perf_counter() - t_target
            print(f"  {target.name}: {k}/{n} killed, {wall[target.name]:.0f} s, load {os.getloadavg()[0]:.1f}",
                  flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    elapsed = time.perf_counter() - t_all
    (args.out / "mutants.json").write_text(json.dumps([asdict(m) for m in results], indent=1) + "\n")
    lines_md = ["| module | mutants | killed | survived | equivalent | score | wall |", "|---|---|---|---|---|---|---|"]
    for target in targets:
        ms = [m for m in results if m.module == target.name]
        k = sum(m.status in ("killed", "timeout") for m in ms)
        s = sum(m.status == "survived" for m in ms)
        e = sum(m.status == "equivalent" for m in ms)
        score = f"{100 * k / (k + s):.1f} %" if k + s else "–"
        secs = f"{wall[target.name]:.0f} s" if target.name in wall else "–"
        lines_md.append(f"| {target.name} (`{target.path}`) | {len(ms)} | {k} | {s} | {e} | {score} | {secs} |")
    lines_md += ["", f"{elapsed:.0f} s on {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}", "", "Survivors:"]
    lines_md += [f"- `{m.path}:{m.line}` {m.description}: `{m.source_line}`" for m in results if m.status == "survived"]
    lines_md += ["", "Equivalent:"]
    lines_md += [f"- `{m.path}:{m.line}` {m.description}: {m.reason}" for m in results if m.status == "equivalent"]
    (args.out / "summary.md").write_text("\n".join(lines_md) + "\n")
    print("\n".join(lines_md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
