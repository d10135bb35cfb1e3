"""Ctrl-C: one line (what was kept, the command that resumes), exit 130, temporary files swept,
no traceback -- one handler (lightlab.io.interrupt) for every command."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lightlab.io.atomic import TMP_SUFFIX
from lightlab.io.interrupt import INTERRUPT_EXIT_CODE, children_ignore_sigint, report_interrupt

ROOT = Path(__file__).resolve().parents[1]


def test_report_interrupt_sweeps_and_prints_one_line(tmp_path):
    (tmp_path / "a").mkdir()
    stale = tmp_path / "a" / f".x.png.999999-1{TMP_SUFFIX}"  # a dead writer's temporary file
    stale.write_bytes(b"half")
    buf = io.StringIO()
    argv = ["eval", "DS", "r.csv", "--out", str(tmp_path)]
    assert report_interrupt("eval", argv, str(tmp_path), stream=buf) == INTERRUPT_EXIT_CODE == 130
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1 and "interrupted; kept" in lines[0]
    assert lines[0].endswith("resume with: lightlab eval DS r.csv --out " + str(tmp_path))
    assert not stale.exists() and "1 temporary file(s) removed" in lines[0]


def test_children_started_inside_the_block_ignore_ctrl_c():
    code = "import signal, time; time.sleep(30)"
    with children_ignore_sigint() as started:
        child = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE)
        started()
    try:
        time.sleep(1.0)
        child.send_signal(signal.SIGINT)  # blocked in the child: nothing happens
        time.sleep(0.5)
        assert child.poll() is None
    finally:
        child.kill()
        child.wait()
    assert b"Traceback" not in child.stderr.read()


def test_sigint_mid_render_prints_one_line_and_exits_130(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "lightlab", "render", "recipes/quickstart.yaml", "--out", str(out),
           "--set", "camera.width=64", "--set", "camera.height=48", "--set", "render.spp=4"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.time() + 240
    while time.time() < deadline and p.poll() is None and not list(out.glob("test_*/*/rgb/*.png")):
        time.sleep(0.2)  # wait until the render has written an image: mid-render
    if p.poll() is not None:
        pytest.fail(f"render ended before it could be interrupted: {p.communicate()[1][-2000:]}")
    p.send_signal(signal.SIGINT)
    # one Ctrl-C is enough: one that a library swallows is recorded and raised at the next view
    # (it was lost once in a CI run of session 8: the render ran on and exited 0)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    last = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert len(last) == 1 and last[0].startswith("lightlab render: interrupted; kept every image")
    assert "resume with: lightlab render recipes/quickstart.yaml --out " + str(out) in last[0]
    assert not list(out.rglob(f"*{TMP_SUFFIX}"))


def test_a_swallowed_ctrl_c_is_still_recorded_and_raised_at_the_next_checkpoint():
    import threading

    from lightlab.io.interrupt import interrupt_requested, raise_if_interrupted, sticky_interrupts

    with sticky_interrupts():
        assert not interrupt_requested()
        try:  # a library that catches the KeyboardInterrupt and carries on (as drjit can inside mi.render)
            threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGINT)).start()
            time.sleep(2.0)
        except KeyboardInterrupt:
            pass
        assert interrupt_requested()
        with pytest.raises(KeyboardInterrupt):
            raise_if_interrupted()


def test_cli_reports_a_ctrl_c_that_the_command_swallowed(monkeypatch, capsys):
    import argparse

    import lightlab.cli as cli

    def swallowing_command(args) -> int:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(2.0)
        except KeyboardInterrupt:
            pass
        return 0  # the command "finished": without the record, the interrupt would be lost (exit 0)

    def parser():
        p = argparse.ArgumentParser(prog="lightlab")
        sub = p.add_subparsers(dest="command")
        q = sub.add_parser("render")
        q.add_argument("--out")
        q.set_defaults(func=swallowing_command)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main(["render", "--out", "nowhere"]) == INTERRUPT_EXIT_CODE
    err = capsys.readouterr().err
    assert err.count("interrupted") == 1 and "resume with: lightlab render --out nowhere" in err


def test_ctrl_c_inside_the_children_block_is_raised_once_they_are_started():
    import threading

    with pytest.raises(KeyboardInterrupt):
        with children_ignore_sigint() as started:
            # delivered to another thread, as the kernel may do while this one blocks SIGINT:
            # Python would raise it here, in the middle of starting the workers
            threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGINT)).start()
            time.sleep(1.0)  # no KeyboardInterrupt inside the block ...
            reached = True
            started()  # ... but here, once the workers can be stopped
    assert reached


@pytest.mark.parametrize("wait_for", ["start", "image"])
def test_ctrl_c_to_the_whole_group_with_two_workers_is_one_line(tmp_path, wait_for):
    """A terminal sends Ctrl-C to every process of the foreground group: the parent and its
    spawn workers. Either while the workers start or mid-render: one line, exit 130, no worker
    traceback, no process left running (issue 22; was 2 of 8 runs with a traceback)."""
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "lightlab", "render", "recipes/quickstart.yaml", "--out", str(out), "--workers", "2",
           "--set", "camera.width=64", "--set", "camera.height=48", "--set", "render.spp=4"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True)
    deadline = time.time() + 240
    ready = (lambda: (out / "lightlab_info.json").exists() or (out / "recipe.yaml").exists()) if wait_for == "start" \
        else (lambda: bool(list(out.glob("test_*/*/rgb/*.png"))))
    while time.time() < deadline and p.poll() is None and not ready():
        time.sleep(0.1)
    if p.poll() is not None:
        pytest.fail(f"render ended before it could be interrupted: {p.communicate()[1][-2000:]}")
    os.killpg(p.pid, signal.SIGINT)
    try:
        _, err = p.communicate(timeout=120)
    finally:
        left = subprocess.run(["pgrep", "-g", str(p.pid)], capture_output=True, text=True).stdout.split()
        alive = [pid for pid in left if Path(f"/proc/{pid}/stat").exists()
                 and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]
        if alive:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == INTERRUPT_EXIT_CODE, err
    assert "Traceback" not in err, err
    assert sum("interrupted" in ln for ln in err.splitlines()) == 1, err
    assert not alive, f"processes left running after the interrupt: {alive}"
