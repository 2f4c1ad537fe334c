"""Fault injection (issue 21): damaged artifacts, crafted files, bad outputs, concurrent and killed writers.

Every case copies a good artifacts folder (and the training clip it tracks)
into a scratch folder, damages something, runs the command in-process
through the CLI (``typer.testing.CliRunner``; one case runs a real process
and kills it) and classifies what happened:

- ``clear error``: exit code 2, one line ``colorglove: error: ...``, no traceback;
- ``correct result``: exit code 0 and the result equals the undamaged run's
  (or what the case says is right, e.g. a warning for a missing priors.h5);
- ``traceback``: any other exception reached the user;
- ``silent wrong``: exit code 0 with a result that differs from the right one;
- ``data lost``: a file that existed before (a previous result, an input, a
  user's file) changed or vanished when it should not have.

``tests/test_faults.py`` runs every case against the ``tiny_artifacts``
fixture and asserts "clear error" or "correct result".  Run this file to
write the table in docs/faults.md:

    PYTHONPATH=.. python tests/fault_suite.py [--artifacts FOLDER] [--out docs/faults.md]

(it replaces only the part of docs/faults.md between its two marker comments)

(without ``--artifacts`` it builds the tests' tiny preset into /tmp first).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

CLEAR, CORRECT, TRACEBACK, WRONG, LOST = "clear error", "correct result", "traceback", "silent wrong", "data lost"
OUTCOMES = (CLEAR, CORRECT, TRACEBACK, WRONG, LOST)
MAX_FRAMES = 6
#: What ``track`` loads (features.h5 is the build's: the tracker re-ranks against rerank.h5).
RUNTIME = ("glove", "database", "rerank", "codes", "colors", "priors")


@dataclass
class Ctx:
    """One case's scratch world: ``art`` (a copy of the good artifacts), ``clip`` (a copy of a video),
    ``tmp`` (a folder for outputs) and ``baseline`` (the undamaged run's JSONL records)."""

    art: Path
    clip: Path
    tmp: Path
    baseline: list[dict]


@dataclass
class Run:
    code: int
    stderr: str
    exception: BaseException | None


def cli(args: list[str]) -> Run:
    """Run the colorglove CLI in-process."""
    from typer.testing import CliRunner

    from colorglove.cli import app

    r = CliRunner().invoke(app, [str(a) for a in args])
    exc = r.exception if r.exception is not None and not isinstance(r.exception, SystemExit) else None
    run = Run(r.exit_code, r.stderr if hasattr(r, "stderr") else r.output, exc)
    errors = [line for line in run.stderr.splitlines() if line.startswith("colorglove: ")]
    LAST_MESSAGE[0] = errors[-1] if errors else (repr(exc) if exc else "")
    return run


LAST_MESSAGE = [""]  # the last CLI error line (for the table's detail rows)


def clear_error(run: Run) -> bool:
    lines = run.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("colorglove: error: ")]
    return run.code == 2 and run.exception is None and len(errors) == 1 and "Traceback" not in run.stderr


def records(path: Path) -> list[dict]:
    """The frame records of a track JSONL (the output schema's header left out)."""
    return _frames([json.loads(line) for line in path.read_text().splitlines()])


def _frames(recs: list[dict]) -> list[dict]:
    from colorglove.runtime.output import is_header

    return [r for r in recs if not is_header(r)]


def same_results(a: list[dict], b: list[dict], tol_mm: float = 1e-3) -> bool:
    if len(a) != len(b) or [r["found"] for r in a] != [r["found"] for r in b]:
        return False
    return all(np.allclose(x["keypoints_mm"], y["keypoints_mm"], atol=tol_mm) for x, y in zip(a, b, strict=True)
               if x["found"])


def track(ctx: Ctx, *extra, source=None, out=None, art=None) -> tuple[Run, Path]:
    out = out or ctx.tmp / "track.jsonl"
    run = cli(["track", str(source or ctx.clip), "--artifacts", str(art or ctx.art), "--out", str(out),
               "--max-frames", str(MAX_FRAMES), *extra])
    return run, out


def judge_track(ctx: Ctx, run: Run, out: Path, expect_error: bool) -> str:
    """The outcome of a track run whose right answer is an error (expect_error) or the baseline."""
    if run.exception is not None:
        return TRACEBACK
    if clear_error(run):
        return CLEAR if expect_error else WRONG  # refusing good input is wrong too
    if run.code != 0:
        return TRACEBACK
    ok = out.exists() and same_results(records(out), ctx.baseline)
    if expect_error:
        return WRONG
    return CORRECT if ok else WRONG


# --- damaging HDF5 files -----------------------------------------------------------------------


def restamp(path: Path) -> None:
    """Recompute an artifact's recorded hashes after an edit: the damage then passes the hash check,
    which isolates the value checks (shape, dtype, finiteness, structure)."""
    from colorglove.runtime.artifacts import content_hash_of
    from colorglove.runtime.verify import dataset_hashes

    with h5py.File(path, "r+") as f:
        f.attrs["dataset_hashes"] = json.dumps(dataset_hashes(f), sort_keys=True)
        f.attrs["content_hash"] = content_hash_of(f)


def largest_dataset(path: Path) -> str:
    with h5py.File(path, "r") as f:
        found: list[tuple[int, str]] = []
        f.visititems(lambda n, o: found.append((o.nbytes, n)) if isinstance(o, h5py.Dataset)
                     and o.id.get_offset() is not None and o.dtype.kind != "O" else None)
    return max(found)[1]


def float_dataset(path: Path) -> str | None:
    from colorglove.runtime.verify import SPECS

    with h5py.File(path, "r") as f:
        schema = str(f.attrs["schema"])
    for name, (kinds, _, mode) in SPECS[schema].items():
        if "f" in kinds and mode == "finite":
            return name
    return None


def damage_bytes(path: Path, how: str) -> None:
    """Overwrite bytes inside the largest dataset's storage: zeros, or every bit flipped."""
    name = largest_dataset(path)
    with h5py.File(path, "r") as f:
        offset, size = f[name].id.get_offset(), f[name].id.get_storage_size()
    n = min(4096, size)
    start = offset + size // 2 - n // 2
    with open(path, "r+b") as fh:
        fh.seek(start)
        block = fh.read(n)
        fh.seek(start)
        fh.write(bytes(n) if how == "zeroed" else bytes(b ^ 0xFF for b in block))
    if how == "zeroed" and not any(block):
        damage_bytes(path, "bitflip")  # the region was zero already: flip it instead


def rewrite_dataset(path: Path, name: str, fn: Callable[[np.ndarray], np.ndarray | None]) -> None:
    with h5py.File(path, "r+") as f:
        data = f[name][()]
        del f[name]
        new = fn(np.asarray(data))
        if new is not None:
            f.create_dataset(name, data=new)
    restamp(path)


# --- the cases -----------------------------------------------------------------------------------

CASES: dict[str, tuple[str, Callable[[Ctx], str]]] = {}


def case(name: str, group: str):
    def deco(fn):
        CASES[name] = (group, fn)
        return fn
    return deco


def _artifact_case(kind: str, how: str) -> Callable[[Ctx], str]:
    def run_case(ctx: Ctx) -> str:
        from colorglove.runtime.artifacts import default_path

        schema = {"priors": "colorglove.tracking_priors"}.get(kind, f"colorglove.{kind}")
        path = default_path(ctx.art, schema)
        optional = kind == "priors"
        if how == "deleted":
            path.unlink()
        elif how == "truncated":
            os.truncate(path, path.stat().st_size * 6 // 10)
        elif how in ("zeroed", "bitflip"):
            damage_bytes(path, how)
        elif how == "wrong-shape":
            name = largest_dataset(path)
            rewrite_dataset(path, name, lambda a: a.reshape(-1)[: max(1, a.size - 1)])
        elif how == "wrong-dtype":
            name = largest_dataset(path)
            rewrite_dataset(path, name, lambda a: a.astype(np.complex64))
        elif how == "nan-filled":
            name = float_dataset(path)
            rewrite_dataset(path, name, lambda a: np.full_like(a, np.nan))
        elif how == "missing-dataset":
            rewrite_dataset(path, largest_dataset(path), lambda a: None)
        run, out = track(ctx)
        if optional and how == "deleted":  # right answer: tracks with default priors, says so
            if run.exception is not None:
                return TRACEBACK
            return CORRECT if run.code == 0 and "priors.h5 not found" in run.stderr else WRONG
        return judge_track(ctx, run, out, expect_error=True)
    return run_case


for _kind in RUNTIME:
    for _how in ("truncated", "zeroed", "bitflip", "wrong-shape", "wrong-dtype", "nan-filled", "missing-dataset",
                 "deleted"):
        if _how == "nan-filled" and _kind in ("rerank", "colors"):
            continue  # no floating-point data to fill
        CASES[f"{_kind}.h5 {_how}"] = ("damaged artifacts", _artifact_case(_kind, _how))


def _attr_case(kind: str, attr: str, value) -> Callable[[Ctx], str]:
    def run_case(ctx: Ctx) -> str:
        path = ctx.art / f"{kind}.h5"
        with h5py.File(path, "r+") as f:
            f.attrs[attr] = value
        run, out = track(ctx)
        return judge_track(ctx, run, out, expect_error=True)
    return run_case


CASES["database.h5 config not JSON"] = ("crafted artifacts", _attr_case("database", "config", "{not json"))
CASES["database.h5 config distance NaN"] = ("crafted artifacts", _attr_case(
    "database", "config", json.dumps({"render": {"distance_mm": float("nan")}})))
CASES["database.h5 negative camera distance"] = ("crafted artifacts", _attr_case(
    "database", "config", json.dumps({"render": {"distance_mm": -550.0}})))


@case("database.h5 negative render focal", "crafted artifacts")
def _neg_focal(ctx: Ctx) -> str:
    rewrite_dataset(ctx.art / "database.h5", "render_camera", lambda a: -a)
    return judge_track(ctx, *track(ctx), expect_error=True)


@case("glove.h5 external link", "crafted artifacts")
def _external_link(ctx: Ctx) -> str:
    secret = ctx.tmp / "secret.h5"
    with h5py.File(secret, "w") as f:
        f["data"] = np.zeros((5, 3))
    path = ctx.art / "glove.h5"
    with h5py.File(path, "r+") as f:
        del f["skeleton/rest_keypoints"]
        f["skeleton/rest_keypoints"] = h5py.ExternalLink(str(secret), "/data")
    return judge_track(ctx, *track(ctx), expect_error=True)


@case("glove.h5 external storage", "crafted artifacts")
def _external_storage(ctx: Ctx) -> str:
    raw = ctx.tmp / "raw.bin"
    raw.write_bytes(np.zeros((21, 3)).tobytes())
    path = ctx.art / "glove.h5"
    with h5py.File(path, "r+") as f:
        del f["skeleton/rest_keypoints"]
        f.create_dataset("skeleton/rest_keypoints", shape=(21, 3), dtype="f8", external=[(str(raw), 0, 21 * 3 * 8)])
    return judge_track(ctx, *track(ctx), expect_error=True)


@case("copied folder", "moved folders")
def _copied(ctx: Ctx) -> str:
    dst = ctx.tmp / "copy"
    shutil.copytree(ctx.art, dst)
    return judge_track(ctx, *track(ctx, art=dst), expect_error=False)


@case("moved folder", "moved folders")
def _moved(ctx: Ctx) -> str:
    dst = ctx.tmp / "moved"
    shutil.move(ctx.art, dst)
    return judge_track(ctx, *track(ctx, art=dst), expect_error=False)


@case("moved folder, stale database", "moved folders")
def _moved_stale(ctx: Ctx) -> str:
    # The glove changes after the database was rendered (another design); the database is stale.
    dst = ctx.tmp / "moved"
    shutil.move(ctx.art, dst)
    with h5py.File(dst / "glove.h5", "r+") as f:
        f["patch_color"][...] = np.roll(f["patch_color"][()], 1)
    restamp(dst / "glove.h5")
    return judge_track(ctx, *track(ctx, art=dst), expect_error=True)


# --- outputs ---------------------------------------------------------------------------------------


def _unchanged(path: Path, before: bytes) -> bool:
    return path.exists() and path.read_bytes() == before


@case("--out equal to the source video", "outputs")
def _out_is_source(ctx: Ctx) -> str:
    before = ctx.clip.read_bytes()
    run, _ = track(ctx, out=ctx.clip)
    if not _unchanged(ctx.clip, before):
        return LOST
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("--overlay equal to the source video", "outputs")
def _overlay_is_source(ctx: Ctx) -> str:
    before = ctx.clip.read_bytes()
    run, _ = track(ctx, "--overlay", str(ctx.clip))
    if not _unchanged(ctx.clip, before):
        return LOST
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("--out equal to an artifact", "outputs")
def _out_is_artifact(ctx: Ctx) -> str:
    target = ctx.art / "codes.h5"
    before = target.read_bytes()
    run, _ = track(ctx, out=target)
    if not _unchanged(target, before):
        return LOST
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("--out equal to --overlay", "outputs")
def _out_is_overlay(ctx: Ctx) -> str:
    out = ctx.tmp / "same.avi"
    run, _ = track(ctx, "--overlay", str(out), out=out)
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("existing --out, misspelt source", "outputs")
def _misspelt(ctx: Ctx) -> str:
    out = ctx.tmp / "track.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in ctx.baseline))
    before = out.read_bytes()
    run, _ = track(ctx, source=ctx.tmp / "no-such-video.avi", out=out)
    if not _unchanged(out, before):
        return LOST
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("existing --out, truncated source", "outputs")
def _truncated_source(ctx: Ctx) -> str:
    out = ctx.tmp / "track.jsonl"
    out.write_text("old\n")
    video = ctx.tmp / "cut.avi"
    data = ctx.clip.read_bytes()
    video.write_bytes(data[: len(data) // 10])  # fewer frames left than --max-frames asks for
    run, _ = track(ctx, source=video, out=out)
    if not out.exists():
        return LOST
    got = records(out) if out.read_text() != "old\n" else []
    if run.exception is not None:
        return TRACEBACK
    # right: an error, and every frame read before the cut kept, equal to the full run's frames
    # (the last one read may be a half-decoded image: its result is the tracker's on that image)
    if clear_error(run) and got and same_results(got[:-1], ctx.baseline[: len(got) - 1]):
        return CLEAR
    return LOST if not got else WRONG


def _mount(path: Path, options: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    return r.returncode == 0


def _umount(path: Path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


@case("--out on a read-only file system", "outputs")
def _read_only(ctx: Ctx) -> str:
    mnt = ctx.tmp / "ro"
    if not _mount(mnt, "ro,size=64k"):
        return "n/a"
    try:
        run, _ = track(ctx, out=mnt / "track.jsonl")
    finally:
        _umount(mnt)
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("--out on a full disk", "outputs")
def _full_disk(ctx: Ctx) -> str:
    mnt = ctx.tmp / "full"
    if not _mount(mnt, "size=12k"):  # room for about 3 records of 3-4 kB: the disk fills midway
        return "n/a"
    try:
        out = mnt / "track.jsonl"
        run, _ = track(ctx, out=out)
        got = records(out) if out.exists() else None  # every kept line must parse
        leftovers = [p.name for p in mnt.iterdir() if p.name != "track.jsonl"]
    except ValueError:
        return WRONG  # a broken last line
    finally:
        _umount(mnt)
    if run.exception is not None:
        return TRACEBACK
    if not clear_error(run) or leftovers:
        return WRONG
    return CLEAR if got is None or same_results(got, ctx.baseline[: len(got)]) else WRONG


@case("--overlay into a missing folder on a read-only fs", "outputs")
def _overlay_ro(ctx: Ctx) -> str:
    mnt = ctx.tmp / "ro2"
    if not _mount(mnt, "ro,size=64k"):
        return "n/a"
    try:
        out = ctx.tmp / "track.jsonl"
        out.write_text("old\n")
        run, _ = track(ctx, "--overlay", str(mnt / "sub" / "o.avi"), out=out)
    finally:
        _umount(mnt)
    if out.read_text() != "old\n":
        return LOST
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


LOCK_HOLDER = """
import sys, time
from colorglove.runtime.safe_io import FileLock
lock = FileLock(sys.argv[1]).acquire()
print("locked", flush=True)
time.sleep(120)
"""


@case("second writer of one --out", "concurrency")
def _second_writer(ctx: Ctx) -> str:
    out = ctx.tmp / "track.jsonl"
    env = {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", str(Path(__file__).resolve().parents[2]))}
    holder = subprocess.Popen([sys.executable, "-c", LOCK_HOLDER, str(out)], stdout=subprocess.PIPE, text=True,
                              env=env)
    try:
        holder.stdout.readline()  # "locked"
        run, _ = track(ctx, out=out)
    finally:
        holder.kill()
        holder.wait()
    ok = clear_error(run) and str(holder.pid) in run.stderr
    return CLEAR if ok else TRACEBACK if run.exception else WRONG


@case("stale lock of a killed writer", "concurrency")
def _stale_lock(ctx: Ctx) -> str:
    out = ctx.tmp / "track.jsonl"
    (ctx.tmp / "track.jsonl.lock").write_text("999999\n")  # no such process; nobody holds the flock
    return judge_track(ctx, *track(ctx, out=out), expect_error=False)


@case("second writer of one artifact", "concurrency")
def _second_artifact_writer(ctx: Ctx) -> str:
    from colorglove.runtime.artifacts import write_artifact
    from colorglove.runtime.errors import ColorgloveError
    from colorglove.runtime.safe_io import FileLock

    target = ctx.tmp / "test.h5"
    with FileLock(target):
        try:
            write_artifact(target, "colorglove.test_artifact", config={}, datasets={"x": np.zeros(3)})
        except ColorgloveError:
            return CLEAR if not target.exists() else WRONG
        except Exception:  # noqa: BLE001
            return TRACEBACK
    return WRONG


@case("track killed with SIGKILL midway", "killed processes")
def _killed(ctx: Ctx) -> str:
    out = ctx.tmp / "track.jsonl"
    out.write_text("previous\n")
    env = {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", str(Path(__file__).resolve().parents[2]))}
    p = subprocess.Popen([sys.executable, "-m", "colorglove", "track", str(ctx.clip), "--artifacts", str(ctx.art),
                          "--out", str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    partial: list[Path] = []
    while time.time() < deadline and p.poll() is None:
        partial = list(ctx.tmp.glob("track.partial-*.jsonl"))
        # header + 3 records: with the last possibly cut by the kill, 2 complete frames remain to compare
        if partial and partial[0].read_text().count("\n") >= 4:
            break
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):
        os.kill(p.pid, signal.SIGKILL)
    p.wait()
    if out.read_text() != "previous\n":
        return LOST
    if not partial:
        return WRONG
    lines = partial[0].read_text().splitlines()
    complete = _frames([json.loads(line) for line in lines[:-1]])  # the last may be cut by the kill
    # The tracker may get further than the baseline's MAX_FRAMES between two polls (it is fast now):
    # compare what both have.
    n = min(len(complete), len(ctx.baseline))
    return CORRECT if n >= 2 and same_results(complete[:n], ctx.baseline[:n]) else WRONG


# --- synth, render, config, inputs --------------------------------------------------------------------


@case("synth into a folder of user files", "outputs")
def _synth_user_folder(ctx: Ctx) -> str:
    folder = ctx.tmp / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("precious")
    run = cli(["synth", str(folder), "--artifacts", str(ctx.art), "--seconds", "0.1", "--motion", "rigid",
               "-c", "small"])
    if not (folder / "thesis.tex").exists():
        return LOST
    return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG


@case("render resume with a truncated chunk", "killed processes")
def _render_chunk(ctx: Ctx) -> str:
    from colorglove.pipeline.stages import render
    from colorglove.runtime.config import Config

    with h5py.File(ctx.art / "database.h5", "r") as f:  # the configuration the database was built with
        cfg = Config(json.loads(f.attrs["config"]))
    render.run(cfg, ctx.art, overwrite=True, stop_after_chunks=2)
    chunks = sorted((ctx.art / "database.h5.chunks").glob("chunk_*.npz"))
    if not chunks:
        return WRONG
    os.truncate(chunks[0], chunks[0].stat().st_size // 3)  # what a full disk or a crash mid-save leaves
    (ctx.art / "database.h5").unlink()  # the killed run had not written it yet
    try:
        render.run(cfg, ctx.art)
    except Exception:  # noqa: BLE001
        return TRACEBACK
    with h5py.File(ctx.art / "database.h5", "r") as f, h5py.File(ctx.art / "database.ref.h5", "r") as g:
        return CORRECT if np.array_equal(f["tiny"][()], g["tiny"][()]) else WRONG


def _config_case(args: list[str]) -> Callable[[Ctx], str]:
    def run_case(ctx: Ctx) -> str:
        args2 = [a.replace("{tmp}", str(ctx.tmp)) for a in args]
        if "{tmp}/binary.toml" in " ".join(args):
            (ctx.tmp / "binary.toml").write_bytes(bytes(range(256)) * 4)
        if "{tmp}/dir.toml" in " ".join(args):
            (ctx.tmp / "dir.toml").mkdir()
        run = cli(args2)
        return CLEAR if clear_error(run) else TRACEBACK if run.exception else WRONG
    return run_case


for _name, _args in {
    "--set hand.scale=nan": ["config", "--set", "hand.scale=nan"],
    "--set render.distance_mm=inf": ["config", "--set", "render.distance_mm=inf"],
    "--set synth.fps=-inf": ["config", "--set", "synth.fps=-inf"],
    "binary .toml": ["config", "-c", "{tmp}/binary.toml"],
    "a folder named x.toml": ["config", "-c", "{tmp}/dir.toml"],
}.items():
    CASES[_name] = ("configuration", _config_case(_args))


@case("source: a folder without images", "inputs")
def _empty_folder(ctx: Ctx) -> str:
    (ctx.tmp / "empty").mkdir()
    run, out = track(ctx, source=ctx.tmp / "empty")
    return judge_track(ctx, run, out, expect_error=True)


@case("source: random bytes named .avi", "inputs")
def _garbage(ctx: Ctx) -> str:
    g = ctx.tmp / "garbage.avi"
    g.write_bytes(np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    run, out = track(ctx, source=g)
    return judge_track(ctx, run, out, expect_error=True)


# --- running ----------------------------------------------------------------------------------------


def prepare(good: Path, scratch: Path) -> Ctx:
    """A fresh copy of the good artifacts and of its first training clip, plus the baseline."""
    scratch.mkdir(parents=True, exist_ok=True)
    art = scratch / "art"
    shutil.copytree(good, art, ignore=shutil.ignore_patterns("training", "*.png"))
    clip = scratch / "clip.avi"
    shutil.copy(sorted(good.glob("training/*/video.avi"))[0], clip)
    tmp = scratch / "tmp"
    tmp.mkdir()
    key = str(good.resolve())
    if key not in _BASELINES:
        base = scratch / "baseline.jsonl"
        run = cli(["track", str(clip), "--artifacts", str(good), "--out", str(base), "--max-frames", str(MAX_FRAMES)])
        assert run.code == 0, run.stderr
        _BASELINES[key] = records(base)
    return Ctx(art, clip, tmp, _BASELINES[key])


_BASELINES: dict[str, list[dict]] = {}


def run_case(name: str, good: Path, scratch: Path) -> str:
    from colorglove.runtime import verify

    ctx = prepare(good, scratch)
    verify.forget()
    if name.startswith("render"):
        shutil.copy(ctx.art / "database.h5", ctx.art / "database.ref.h5")
    LAST_MESSAGE[0] = ""
    import logging

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.__stderr__, force=True)
    try:
        return CASES[name][1](ctx)
    except Exception:  # noqa: BLE001 - an exception inside the harness's own damage step
        import traceback

        traceback.print_exc()
        return TRACEBACK


def table(results: dict[str, str], messages: dict[str, str] | None = None) -> str:
    groups: dict[str, dict[str, int]] = {}
    for name, outcome in results.items():
        if outcome == "n/a":
            continue
        g = groups.setdefault(CASES[name][0], dict.fromkeys(OUTCOMES, 0))
        g[outcome] += 1
    rows = ["| fault group | cases | " + " | ".join(OUTCOMES) + " |", "|---|---:|" + "---:|" * len(OUTCOMES)]
    total = dict.fromkeys(OUTCOMES, 0)
    for g, counts in groups.items():
        rows.append(f"| {g} | {sum(counts.values())} | " + " | ".join(str(counts[o]) for o in OUTCOMES) + " |")
        for o in OUTCOMES:
            total[o] += counts[o]
    rows.append(f"| **all** | **{sum(total.values())}** | " + " | ".join(f"**{total[o]}**" for o in OUTCOMES) + " |")
    messages = messages or {}

    def cell(text: str) -> str:
        text = text if len(text) <= 160 else text[:157] + "..."
        return text.replace("|", "\\|").replace("`", "'")

    detail = ["", "| group | case | outcome | what the user saw |", "|---|---|---|---|"] + [
        f"| {CASES[n][0]} | {n} | {o} | {cell(messages.get(n, ''))} |" for n, o in results.items()]
    return "\n".join(rows + detail) + "\n"


def main() -> None:
    import argparse
    import tempfile

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, help="a built artifacts folder with training clips")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "faults.md")
    parser.add_argument("-k", default="", help="only cases whose name contains this")
    args = parser.parse_args()
    good = args.artifacts
    if good is None:
        from colorglove.apps.build import build_all
        from colorglove.runtime.config import resolve

        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from conftest import TINY_OVERRIDES

        good = Path(tempfile.gettempdir()) / "colorglove-fault-suite-artifacts"
        build_all(resolve("small", TINY_OVERRIDES), good)
    results, messages = {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        for i, name in enumerate(n for n in CASES if args.k in n):
            results[name] = run_case(name, good, Path(scratch) / f"case{i}")
            messages[name] = LAST_MESSAGE[0].replace(scratch, "...").replace(str(good), "ARTIFACTS")
            print(f"{results[name]:15s} {name}: {messages[name]}", flush=True)
    write_table(args.out, table(results, messages))
    print(f"wrote {args.out}")


BEGIN, END = "<!-- fault-table: written by tests/fault_suite.py -->", "<!-- /fault-table -->"


def write_table(path: Path, text: str) -> None:
    """Replace the table between the markers of ``path`` (the whole file if it has none), atomically."""
    from colorglove.runtime.safe_io import atomic_output

    old = path.read_text() if path.exists() else ""
    if BEGIN in old and END in old:
        new = old[: old.index(BEGIN) + len(BEGIN)] + "\n" + text + old[old.index(END):]
    else:
        new = f"{BEGIN}\n{text}{END}\n"
    with atomic_output(path) as tmp:
        tmp.write_text(new)


if __name__ == "__main__":
    main()
