"""The `colorglove` namespace: every package folder is installed, a wheel carries its presets,
and a user's own `runtime.py` or `pipeline.py` in the working folder breaks nothing."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {"tests", "docs", "artifacts", "configs", "out", "bench-out", "build"}


def _package_folders() -> set[str]:
    found = {"colorglove"}
    for init in ROOT.rglob("__init__.py"):
        rel = init.parent.relative_to(ROOT)
        if rel.parts and (rel.parts[0] in SKIP_DIRS or rel.parts[0].startswith(".")):
            continue
        if rel.parts:
            found.add("colorglove." + ".".join(rel.parts))
    return found


def test_every_package_folder_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert _package_folders() == listed


def test_runtime_imports_nothing_above_it():
    bad = []
    for path in (ROOT / "runtime").rglob("*.py"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            stripped = line.strip()
            if stripped.startswith(("from colorglove.pipeline", "from colorglove.apps", "import colorglove.pipeline",
                                    "import colorglove.apps", "from colorglove.cli", "import pyrender", "import sklearn")):
                bad.append(f"{path.relative_to(ROOT)}:{n}: {stripped}")
    assert not bad, bad


def test_pipeline_imports_no_application():
    bad = [f"{p.relative_to(ROOT)}:{n}" for p in (ROOT / "pipeline").rglob("*.py")
           for n, line in enumerate(p.read_text().splitlines(), 1)
           if line.strip().startswith(("from colorglove.apps", "import colorglove.apps", "from colorglove.cli"))]
    assert not bad, bad


def _run(cmd: list[str], cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_wheel_installs_into_a_fresh_venv_with_its_presets(tmp_path):
    # Built from a copy: setuptools writes build/ and *.egg-info beside the sources.
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "artifacts", "out", "bench-out", "build", "*.egg-info", "__pycache__", "docs"))
    wheels = tmp_path / "wheels"
    built = _run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q", "-w", str(wheels)], tmp_path)
    assert built.returncode == 0, built.stderr
    (wheel,) = wheels.glob("colorglove-*.whl")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    installed = _run([str(py), "-m", "pip", "install", "-q", str(wheel)], tmp_path)
    assert installed.returncode == 0, installed.stderr
    # A user's own modules named like our folders, in the working folder, must not shadow ours.
    work = tmp_path / "work"
    work.mkdir()
    (work / "runtime.py").write_text("raise SystemExit('the user runtime.py was imported')\n")
    (work / "pipeline.py").write_text("raise SystemExit('the user pipeline.py was imported')\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    cli = env_dir / "bin" / "colorglove"
    help_ = _run([str(cli), "build-database", "-c", "small", "--help"], work, env)
    assert help_.returncode == 0, help_.stderr
    assert "--artifacts" in help_.stdout
    config = _run([str(cli), "config", "-c", "small"], work, env)
    assert config.returncode == 0, config.stderr
    assert '"n_database": 4000' in config.stdout
    probe = ("import colorglove, colorglove.runtime.tracker as t, colorglove.runtime.config as c; "
             "print(colorglove.__file__); print(sorted(p.stem for p in c.presets_dir().glob('*.toml')))")
    where = _run([str(py), "-c", probe], work, env)
    assert where.returncode == 0, where.stderr
    assert str(env_dir) in where.stdout.splitlines()[0]
    assert "'default', 'large', 'small'" in where.stdout
    as_module = _run([str(py), "-m", "colorglove", "--version"], work, env)
    assert as_module.returncode == 0 and as_module.stdout.startswith("colorglove "), as_module.stderr
