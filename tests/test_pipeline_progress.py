"""Progress without a terminal: plain lines with counts, rate and ETA, and a heartbeat while
no view finishes (a log must never go quiet while work runs)."""

from __future__ import annotations

import time

from lightlab.pipeline import progress as P


def test_plain_lines_and_heartbeat(monkeypatch, capsys):
    monkeypatch.setattr(P, "HEARTBEAT_S", 0.2)
    monkeypatch.setattr(P.threading.Event, "wait", lambda self, t=None: time.sleep(0.05) or self.is_set())
    with P.ProgressReporter(10, description="tiny: 2 scenes x 5 levels") as rep:
        rep.advance(5)
        time.sleep(0.6)
        rep.advance(5)
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "tiny: 2 scenes x 5 levels: 10 images"
    # on a loaded CPU the heartbeat thread may speak before the first advance: skip its lines
    counts = [line for line in err[1:] if not line.startswith("  still working:")]
    assert counts[0].startswith("  5/10 images,") and "ETA" in counts[0]
    assert any(line.startswith("  still working: 5/10 images") for line in err)
    assert err[-1].startswith("  10/10 images,") and "ETA 0:00" in err[-1]


def test_disabled_prints_nothing(capsys):
    with P.ProgressReporter(10, enabled=False) as rep:
        rep.advance(10)
    assert capsys.readouterr().err == ""


def test_durations_read_as_clock_times():
    assert P.format_duration(65) == "1:05" and P.format_duration(3725) == "1:02:05" and P.format_duration(float("nan")) == "?"
