"""Progress on stderr: tqdm bars drawn as lines in a log and in place on a terminal, the phases
of a long solve, and `--quiet`."""

import io
import os
import pty
import subprocess
import sys
import textwrap

import pytest

from sff_jax._cli.main import main
from sff_jax._runtime.progress import LOG_INTERVAL_S, SolvePhases, progress_bar


def test_in_a_log_each_update_is_a_line_and_updates_are_rate_limited():
    log = io.StringIO()
    bar = progress_bar(1000, initial=100, stream=log, desc="process 1/2")
    for _ in range(900):
        bar.update(1)
    bar.close()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert LOG_INTERVAL_S >= 1 and len(lines) == 2  # the start and the end, not 900 redraws
    assert lines[0].startswith("process 1/2:") and " 100/1000 [" in lines[0]
    assert " 1000/1000 [" in lines[-1] and "scenarios/s" in lines[-1]


def test_a_disabled_bar_writes_nothing():
    log = io.StringIO()
    bar = progress_bar(10, stream=log, enabled=False)
    bar.update(10)
    bar.close()
    with SolvePhases("mpsp", stream=log, enabled=False) as phases:
        phases.phase("compiling")
    assert log.getvalue() == ""


def test_solve_phases_in_a_log():
    log = io.StringIO()
    with SolvePhases("mpsp on x", stream=log) as phases:
        phases.phase("compiling")
        phases.phase("solving")
    lines = log.getvalue().splitlines()
    assert [line.split("  [")[0] for line in lines[:3]] == [
        "mpsp on x: starting", "mpsp on x: compiling", "mpsp on x: solving"]
    assert lines[-1].startswith("mpsp on x: done in ") and len(lines) == 4
    log = io.StringIO()
    with pytest.raises(KeyboardInterrupt), SolvePhases("gmpsp", stream=log) as phases:
        phases.phase("solving")
        raise KeyboardInterrupt
    assert log.getvalue().splitlines()[-1].startswith("gmpsp: stopped in ")


@pytest.mark.skipif(not hasattr(pty, "openpty"), reason="needs a pseudo-terminal")
def test_on_a_terminal_the_bar_redraws_in_place():
    script = textwrap.dedent("""
        import time
        from sff_jax._runtime.progress import SolvePhases, progress_bar
        with SolvePhases("fsdre") as phases:
            phases.phase("solving")
            time.sleep(1.3)  # the ticker redraws once a second
        bar = progress_bar(4)
        for _ in range(4):
            bar.update(1)
        bar.close()
    """)
    leader, follower = pty.openpty()  # a terminal that reports no size: drawn 80 wide
    run = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL,
                           stderr=follower)
    os.close(follower)
    out = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the other end closed
            break
        if not chunk:
            break
        out += chunk
    assert run.wait(timeout=60) == 0
    text = out.decode()
    assert text.count("\rfsdre: solving  [") >= 2  # redrawn by the ticker, on one line
    assert "fsdre: done in " in text and " 4/4 [" in text and "\n" in text


def test_solve_shows_its_phases_unless_quiet(capsys):
    argv = ["solve", "--method", "lqr", "--scenario", "thesis-lqr-circ", "--model", "hcw",
            "--json"]
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert [line.split("  [")[0] for line in err[:3]] == [
        "lqr on thesis-lqr-circ: starting", "lqr on thesis-lqr-circ: compiling",
        "lqr on thesis-lqr-circ: solving"]
    assert err[-1].startswith("lqr on thesis-lqr-circ: done in ")
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""
