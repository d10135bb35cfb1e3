"""Ctrl-C, handled once for every command (``render``, ``eval``, ``study``, ``train``, ...):
one line saying what was kept and the command that resumes, temporary files swept, exit 130,
and worker processes that never see the interrupt themselves (so no worker tracebacks).

A Ctrl-C is never lost: :func:`sticky_interrupts` records it before Python raises
KeyboardInterrupt, so one that a library swallows (a C++ extension that clears the pending
exception, an ``except Exception`` around a Mitsuba call that wraps it) still stops the
command at the next :func:`raise_if_interrupted` checkpoint, or when it returns."""

from __future__ import annotations

import contextlib
import multiprocessing.resource_tracker
import shlex
import signal
import sys
import threading
from pathlib import Path

from lightlab.io.atomic import sweep_temp_files

INTERRUPT_EXIT_CODE = 130  # 128 + SIGINT, the shell's convention

# What an interrupted command leaves behind (every file lightlab writes is written whole:
# a temporary name, then a rename), by sub-command.
_KEPT = {
    "render": "every image already written under {out} (a rerun skips them)",
    "study": "the dataset render, trained units and predictions finished under {out} (a rerun skips them)",
    "eval": "no half-written report (report files are written whole; {out} holds only finished ones)",
    "train": "no half-written checkpoint ({out} is written whole when training ends)",
}


_INTERRUPTED = threading.Event()


def _record_and_raise(signum, frame) -> None:
    _INTERRUPTED.set()
    raise KeyboardInterrupt


@contextlib.contextmanager
def sticky_interrupts():
    """Inside the block a Ctrl-C is recorded (see :func:`interrupt_requested`) and then raised
    as KeyboardInterrupt as usual; the previous handler is restored after. Main thread only
    (elsewhere the block does nothing: Python runs signal handlers in the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _INTERRUPTED.clear()
    old = signal.signal(signal.SIGINT, _record_and_raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def interrupt_requested() -> bool:
    """Whether a Ctrl-C arrived inside :func:`sticky_interrupts`, even one that was swallowed."""
    return _INTERRUPTED.is_set()


def raise_if_interrupted() -> None:
    """A checkpoint (between views, units, steps): raise KeyboardInterrupt if a Ctrl-C arrived
    and was swallowed on its way up."""
    if _INTERRUPTED.is_set():
        raise KeyboardInterrupt


def ignore_sigint() -> None:
    """Initializer of worker processes: Ctrl-C, which the terminal sends to every process of the
    foreground group, is ignored here (this also drops one pending since start-up); the parent
    reports it once and stops the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def children_ignore_sigint():
    """Processes started inside the block never see Ctrl-C, and this process reports it once,
    after they are under a handler that stops them. Yields ``started()``: call it once the
    children are so (e.g. inside ``with pool:``); a Ctrl-C pressed before that is raised there
    (as KeyboardInterrupt), and at the end of the block in any case.

    - The children: SIGINT is blocked in this thread while they start, and the mask is
      inherited through fork and exec (Python leaves it so); their initializer then ignores
      it for good (:func:`ignore_sigint`).
    - This process: blocking SIGINT in one thread does not stop the kernel from handing it to
      another (drjit's, the progress thread), and Python then raises KeyboardInterrupt in the
      main thread anyway -- e.g. halfway through ``Pool()``, leaving workers with no one to
      stop them. So inside the block the handler only records the Ctrl-C, and ``started()``
      raises it.
    - multiprocessing's resource tracker is started first: starting it blocks and then
      *unblocks* SIGINT (Python 3.11 ``resource_tracker.ensure_running``), which inside the block
      would let the first workers start with Ctrl-C live."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    multiprocessing.resource_tracker.ensure_running()
    pressed = []

    def record(signum, frame) -> None:
        _INTERRUPTED.set()
        pressed.append(signum)

    old_handler = signal.signal(signal.SIGINT, record)
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    restored = []

    def started() -> None:
        if restored:
            return
        restored.append(True)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)  # a SIGINT pending on this thread runs `record`
        signal.signal(signal.SIGINT, old_handler)
        if pressed:
            raise KeyboardInterrupt

    try:
        yield started
    finally:
        started()


def report_interrupt(command: str, argv: list[str], out: str | None, stream=None) -> int:
    """Sweep the temporary files under ``out`` (when given), print one line -- what was kept and
    the command that resumes -- and return :data:`INTERRUPT_EXIT_CODE`."""
    stream = stream or sys.stderr
    swept = 0
    if out:
        with contextlib.suppress(OSError):
            if Path(out).is_dir():
                swept = sweep_temp_files(out)
    kept = _KEPT.get(command, "every file already written under {out}").format(out=out or "the output folder")
    tmp = f"; {swept} temporary file(s) removed" if swept else ""
    resume = "lightlab " + shlex.join(argv)
    print(f"lightlab {command}: interrupted; kept {kept}{tmp}; resume with: {resume}", file=stream, flush=True)
    return INTERRUPT_EXIT_CODE
