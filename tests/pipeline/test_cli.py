import json
import subprocess
import sys

import pytest


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "colorglove.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_commands_and_version():
    r = _cli("--help")
    assert r.returncode == 0
    assert "config" in r.stdout
    v = _cli("--version")
    assert v.returncode == 0 and v.stdout.startswith("colorglove ")


def test_config_prints_resolved_json():
    r = _cli("config", "-c", "small", "--set", "poses.n_database=50")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["poses"]["n_database"] == 50


@pytest.mark.parametrize(
    "args, message",
    [
        (["config", "--set", "poses.bogus=1"], "unknown config key poses.bogus"),
        (["config", "-c", "nope"], "unknown preset 'nope'"),
    ],
)
def test_user_mistakes_exit_2_with_one_line_and_no_traceback(args, message):
    r = _cli(*args)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_unknown_command_is_a_usage_error():
    r = _cli("no-such-stage")
    assert r.returncode != 0
    assert "Traceback" not in r.stderr


def test_verbose_shows_the_traceback():
    r = _cli("--verbose", "config", "--set", "poses.bogus=1")
    assert r.returncode != 0
    assert "Traceback" in r.stderr
