"""The repository is self-contained: nothing points outside it (the old contract outside the repository),
and every relative link of the README and docs/ names a file that exists."""
from __future__ import annotations

import re
import subprocess

import pytest


def _tracked(repo_root) -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=repo_root, capture_output=True, text=True,
                             check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.fail("git ls-files failed: the front-door test needs a git checkout")
    return [f for f in out if f.endswith((".py", ".md", ".yaml", ".toml", ".sh", ".txt", ".cfg"))
            or f == "Makefile"]


def test_nothing_points_outside_the_repository(repo_root):
    pattern = re.compile(r"\.\./shared|shared/spec|SYSTEM\.md")
    me = "tests/test_front_door.py"
    hits = [f"{f}:{i}" for f in _tracked(repo_root) if f != me
            for i, line in enumerate((repo_root / f).read_text(errors="replace").splitlines(), 1)
            if pattern.search(line)]
    assert hits == []


def test_the_contract_is_in_the_repository(repo_root):
    text = (repo_root / "docs" / "model.md").read_text()
    for section in ("§1 Plant", "§2 What the controller measures", "§3 Controller", "§4 Reference",
                    "§5 Tuning", "§6 Simulation cases", "§7 Hardware in the loop"):
        assert f"## {section}" in text


def test_relative_links_resolve(repo_root):
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    missing = []
    for md in [repo_root / "README.md", *sorted((repo_root / "docs").glob("*.md"))]:
        for target in link.findall(md.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (md.parent / target).exists():
                missing.append(f"{md.relative_to(repo_root)} -> {target}")
    assert missing == []


def test_live_monitor_decodes_a_running_pair_with_the_shipped_dbc(tmp_path, console_script,
                                                                  subprocess_env, repo_root):
    """The README's live monitor: cantools' curses monitor on the shipped DBC, with the bus
    options of the two-terminal udp_multicast example, shows decoded frames of a running pair
    (in a pseudo-terminal, as a user's terminal would be)."""
    import os
    import select
    import signal
    import time

    pid = os.getpid()
    bus = ["-i", "udp_multicast", "-c", f"239.255.{pid % 250 + 1}.{(pid >> 8) % 250 + 1}",
           "--bus-kwargs", f"port={30000 + pid % 20000}"]
    env = dict(subprocess_env, TERM="xterm", COLUMNS="160", LINES="50")
    emu = subprocess.Popen([console_script("fjr-emulator"), *bus, "--out", str(tmp_path / "emu")],
                           stderr=subprocess.DEVNULL, env=subprocess_env)
    master, slave = os.openpty()
    mon = subprocess.Popen([os.path.join(os.path.dirname(console_script("fjr-sim")), "python"), "-m",
                            "cantools", "monitor", str(repo_root / "fjr_rt" / "data" / "fjr.dbc"), *bus],
                           stdin=slave, stdout=slave, stderr=slave, env=env, start_new_session=True)
    os.close(slave)
    screen = b""
    try:
        time.sleep(3.0)  # both on the bus (numba cache load, curses start-up)
        ctl = subprocess.run([console_script("fjr-controller"), *bus, "--case", "1", "--duration", "1",
                              "--out", str(tmp_path / "ctl")], capture_output=True, text=True,
                             env=subprocess_env, timeout=300)
        assert ctl.returncode == 0, ctl.stderr
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and b"FB_ENC1(" not in screen:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    screen += os.read(master, 1 << 16)
                except OSError:
                    break
    finally:
        for p in (mon, emu):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM if p is emu else signal.SIGINT)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        os.close(master)
    text = screen.decode(errors="replace")
    for frame in ("FB_ENC1(", "FB_DRIVE(", "CMD("):
        assert frame in text, text[-2000:]
    assert "rad" in text and " V" in text  # decoded with units, not raw bytes


def test_case_figure_titles_say_which_gains_ran():
    """Case 2 runs the paper's published gains by default: its figure says so (not "PSO gains"),
    and a run with other gains names them."""
    import dataclasses

    from fjr_rt.config import load_config
    from fjr_rt.figures import gains_label

    class Run:  # gains_label reads only the trace's configuration
        def __init__(self, cfg):
            self.config = cfg

    cfg = load_config(case=2)
    assert gains_label(Run(cfg)).startswith("paper's gains kp=408.89 kd=246.98 ki=13.87")
    ours = dataclasses.replace(cfg, controller=dataclasses.replace(
        cfg.controller, gains=dataclasses.replace(cfg.controller.gains, kp=282.336)))
    label = gains_label(Run(ours))
    assert "paper" not in label and "kp=282.34" in label


def test_emulator_alone_says_it_waits_for_a_controller(tmp_path, capsys):
    from fjr_rt.cli.emulator import main

    status = main(["--interface", "virtual", "--channel", "front-door-alone", "--duration", "0.3",
                   "--out", str(tmp_path / "emu")])
    err = capsys.readouterr().err
    assert status == 0 and "waiting for a controller" in err and "received nothing" in err
