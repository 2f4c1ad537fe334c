"""Every registered command turns a user's mistake into one line on stderr and exit code 2.

The table below has one bad invocation per command.  The test walks the typer
app's registered commands, so a command added without a row here fails
``test_every_command_has_a_bad_argument_case``.  To add a command, add one line:
``"name": ["name", ...args],`` where ``{missing}`` is a path that does not exist,
``{empty}`` an empty folder, ``{file}`` a small text file that is no valid input
of any kind and ``{out}`` a fresh output folder.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from colorglove.cli import app

BAD_ARGUMENTS: dict[str, list[str]] = {
    "config": ["config", "--set", "poses.bogus=1"],  # bad value
    "design-glove": ["design-glove", "-a", "{file}"],  # artifacts folder is a file
    "fit-keypoints": ["fit-keypoints", "{missing}/stb.mat", "-a", "{empty}"],  # missing file
    "collect-poses": ["collect-poses", "-a", "{empty}"],  # folder without glove.h5
    "sample-poses": ["sample-poses", "-a", "{empty}"],
    "render": ["render", "-a", "{empty}"],
    "features": ["features", "-a", "{empty}"],
    "rerank-store": ["rerank-store", "-a", "{empty}"],
    "index-codes": ["index-codes", "-a", "{empty}"],
    "train-codes": ["train-codes", "-a", "{empty}"],
    "calibrate-colors": ["calibrate-colors", "{missing}", "-a", "{empty}"],  # missing folder
    "calibrate-camera": ["calibrate-camera", "{file}", "-a", "{empty}"],  # wrong file
    "learn-priors": ["learn-priors", "{empty}", "-a", "{empty}"],  # folder that is no clip
    "letter-library": ["letter-library", "-a", "{empty}"],
    "letter-model": ["letter-model", "-a", "{empty}"],
    "fingerspell": ["fingerspell", "{missing}/clip.avi", "-a", "{empty}"],
    "build-database": ["build-database", "--stb", "{missing}/stb.mat", "-a", "{out}/art"],
    "bench": ["bench", "--only", "bogus", "-o", "{out}/bench"],  # bad value
    "demo": ["demo", "-a", "{file}", "-o", "{out}/demo"],
    "synth": ["synth", "{out}/clip", "--motion", "bogus", "-a", "{empty}"],  # bad value
    "track": ["track", "{missing}/clip.avi", "-a", "{empty}", "-o", "{out}/track.jsonl"],
    "export": ["export", "{file}", "--bvh", "{out}/hand.bvh", "-a", "{empty}"],  # wrong file
    "stream": ["stream", "{missing}/clip.avi", "--vmc", "localhost:notaport", "-a", "{empty}"],  # bad value
    "glove-guide": ["glove-guide", "--hand", "middle", "-o", "{out}/guide.pdf"],  # bad value
    "app walk": ["app", "walk", "{missing}/clip.avi", "-a", "{empty}"],  # missing file
    "app blocks": ["app", "blocks", "{file}", "-a", "{empty}"],  # wrong file
}


def _registered_commands() -> list[str]:
    """Every command, a sub-app's as "group command" (``app walk``)."""
    names = [c.name or c.callback.__name__ for c in app.registered_commands]
    for group in app.registered_groups:
        names += [f"{group.name} {c.name or c.callback.__name__}" for c in group.typer_instance.registered_commands]
    return sorted(names)


def test_every_command_has_a_bad_argument_case():
    missing = sorted(set(_registered_commands()) - set(BAD_ARGUMENTS))
    assert not missing, f"add a row for {missing} to BAD_ARGUMENTS"
    stale = sorted(set(BAD_ARGUMENTS) - set(_registered_commands()))
    assert not stale, f"BAD_ARGUMENTS names commands that no longer exist: {stale}"


@pytest.mark.parametrize("name", _registered_commands())
def test_a_bad_argument_ends_in_one_line_and_exit_2(name, tmp_path, monkeypatch):
    if name not in BAD_ARGUMENTS:
        pytest.fail(f"no bad-argument case for command {name!r}: add one to BAD_ARGUMENTS")
    empty = tmp_path / "empty"
    empty.mkdir()
    file = tmp_path / "not-an-input.txt"
    file.write_text("not a video, an image, a folder or an artifact\n")
    paths = {"missing": tmp_path / "no-such-folder", "empty": empty, "file": file, "out": tmp_path / "out"}
    args = [a.format(**paths) for a in BAD_ARGUMENTS[name]]
    monkeypatch.chdir(tmp_path)  # nothing a command writes by default lands in the repository
    r = CliRunner().invoke(app, args)
    assert not (r.exception and not isinstance(r.exception, SystemExit)), (
        f"{name} raised {type(r.exception).__name__}: {r.exception}"
    )
    assert r.exit_code == 2, (r.exit_code, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("colorglove: error: "), r.stderr


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_calibrate_colors_on_a_wrong_folder_from_the_shell(tmp_path):
    """The issue's example, as a user runs it: a real process, its real stderr and exit code."""
    r = subprocess.run(
        [sys.executable, "-m", "colorglove", "calibrate-colors", str(tmp_path / "wrong-folder"),
         "-a", str(tmp_path / "art")],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"colorglove: error: {tmp_path / 'wrong-folder'}: expected a synth clip (video.avi + labels/) "
        "or a folder with images/ and masks/"
    ]


def test_track_set_of_a_build_key_is_one_line_before_anything_opens(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["track", "no-such.avi", "--set", "poses.n_database=5000", "-a", str(tmp_path)])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("colorglove: error: --set 'poses.n_database=5000'"), r.stderr
    assert "build-database --set" in lines[0]
