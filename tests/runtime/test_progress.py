"""Progress bars in a log file: whole lines, no carriage returns."""

from __future__ import annotations

import io
import sys

from colorglove.runtime import progress as P


def test_progress_in_a_log_file_writes_whole_lines(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    monkeypatch.setattr(P, "LOG_INTERVAL_S", 0.0)
    for _ in P.progress(range(5), desc="render", unit="entry"):
        pass
    text = log.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert lines and all(line.startswith("render") for line in lines)
    assert "5/5" in lines[-1]


def test_manual_bar_counts_updates(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    with P.progress(total=10, desc="chunks") as bar:
        bar.update(4)
        bar.update(6)
    assert "10/10" in log.getvalue().splitlines()[-1]
