"""Fault injection (issue 21): each case must end in a clear error or a correct result.

The cases and their classification live in ``tests/fault_suite.py`` (which also
writes the table of docs/faults.md); this file runs each against a copy of the
``tiny_artifacts`` fixture.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fault_suite  # noqa: E402


@pytest.mark.parametrize("name", list(fault_suite.CASES))
def test_fault_case(name, tiny_artifacts, tmp_path):
    outcome = fault_suite.run_case(name, tiny_artifacts, tmp_path)
    if outcome == "n/a":
        pytest.skip("needs root to mount a tmpfs")
    assert outcome in (fault_suite.CLEAR, fault_suite.CORRECT), outcome
