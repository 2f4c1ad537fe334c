"""The chunked stages on Dask: a local cluster of two workers, and one that loses a worker
midway, build exactly the serial database; a bad ``--cluster`` is one line of error.

Every cluster here is started on 127.0.0.1 by the test (or by the stage it calls) and
stopped before the test returns.  Uses the session's ``tiny_artifacts`` (read only); every
build writes into ``tmp_path``.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import cloudpickle
import h5py
import numpy as np
import pytest
from distributed.diagnostics.plugin import SchedulerPlugin
from typer.testing import CliRunner

from colorglove.runtime import artifacts as art
from colorglove.runtime.config import resolve

#: Entries (the first of the tiny database) and chunk size of the cluster runs: 6 chunks of 16
#: renders, long enough (~0.1-0.5 s each) that the lost-worker test kills a worker inside one.
N_KILL_POSES = 96
KILL_CHUNK = 16


def _arrays(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file by its path inside it."""
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def _assert_same_arrays(a: Path, b: Path, n: int | None = None) -> None:
    """Same datasets holding the same values (NaN where the other has NaN).  ``n``: ``a`` was built
    from the first ``n`` of ``b``'s entries, so b's per-entry arrays are cut to ``n``."""
    x, y = _arrays(a), _arrays(b)
    assert sorted(x) == sorted(y)
    n_b = len(next(v for k, v in y.items() if k in ("poses", "dts")))
    for k in x:
        want = y[k][:n] if n is not None and y[k].ndim and len(y[k]) == n_b else y[k]
        np.testing.assert_array_equal(x[k], want, err_msg=f"{a.name}:{k}")


def _inputs_folder(tmp_path: Path, tiny_artifacts: Path, name: str, n: int | None = None) -> Path:
    """A folder with the fixture's glove and its database poses (the first ``n``)."""
    folder = tmp_path / name
    folder.mkdir()
    shutil.copy(art.default_path(tiny_artifacts, "colorglove.glove"), folder / "glove.h5")
    src = art.default_path(tiny_artifacts, "colorglove.database_poses")
    if n is None:
        shutil.copy(src, folder / "database_poses.h5")
    else:
        with art.open_artifact(src, "colorglove.database_poses") as a:
            poses, config = a["poses"][:n], a.config
        art.write_artifact(folder / "database_poses.h5", "colorglove.database_poses", config=config,
                           datasets={"poses": poses})
    return folder


# ---------------------------------------------------------------------------
# --cluster values (no cluster started)
# ---------------------------------------------------------------------------


def test_cluster_values_parse_and_garbage_is_a_config_error():
    from colorglove.pipeline.cluster import ClusterSpec, parse_cluster
    from colorglove.runtime.errors import ConfigError

    assert parse_cluster(None) == ClusterSpec("local")
    assert parse_cluster("local") == ClusterSpec("local")
    assert parse_cluster("local:3") == ClusterSpec("local", n_workers=3)
    assert parse_cluster("serial") == ClusterSpec("serial")
    assert parse_cluster("tcp://10.0.0.5:8786") == ClusterSpec("remote", address="tcp://10.0.0.5:8786")
    assert parse_cluster("tls://sched.example.org:8786").address == "tls://sched.example.org:8786"
    for bad in ("", "locale", "local:", "local:0", "local:-1", "local:2.5", "local:999", "tcp://host",
                "tcp://host:99999", "http://host:8786", "host:8786", "tcp://:8786"):
        with pytest.raises(ConfigError, match="--cluster"):
            parse_cluster(bad)


@pytest.mark.parametrize("command", ["build-database", "render", "features"])
def test_cluster_garbage_is_one_line_and_exit_2_before_any_work(command, tmp_path, monkeypatch):
    from colorglove.cli import app

    # The CLI points the root logger at CliRunner's stream, closed after the call: keep that
    # handler out of the later tests' logging.
    monkeypatch.setattr(logging.root, "handlers", [])
    monkeypatch.setattr(logging.root, "level", logging.root.level)
    out = tmp_path / "art"
    r = CliRunner().invoke(app, [command, "--cluster", "tcp:/nowhere", "-c", "small", "-a", str(out)])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines() if hasattr(r, "stderr") else r.output.strip().splitlines()
    assert len(lines) == 1 and "--cluster 'tcp:/nowhere'" in lines[0]
    assert not out.exists()  # refused before design-glove (or any stage) wrote anything


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
def test_unreachable_scheduler_is_a_cluster_error(monkeypatch):
    import socket

    from colorglove.pipeline import cluster

    with socket.socket() as s:  # a port nobody listens on (bound, never listening)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
        with pytest.raises(cluster.ClusterError, match=f"cannot reach a Dask scheduler at tcp://127.0.0.1:{port}"):
            cluster.Session(f"tcp://127.0.0.1:{port}", default_workers=1, platform="osmesa").client()


def _has_renderer() -> bool:
    """On a worker: whether this process holds render's renderer."""
    from colorglove.pipeline.stages import render

    return "renderer" in render._W


def test_a_worker_that_cannot_see_the_artifacts_folder_says_so(tmp_path):
    """What a task raises on a worker without the shared folder (the client re-raises it as is)."""
    from colorglove.pipeline.stages import features, render
    from colorglove.runtime.errors import InputError

    missing = str(tmp_path / "not-mounted" / "database.h5.chunks")
    with pytest.raises(InputError, match="mounts at the same path"):
        render.render_chunk_task(missing, 0, np.zeros((1, 26)), ("glove.h5", 64, 100.0, 40, "osmesa"), False)
    with pytest.raises(InputError, match="mounts at the same path"):
        features.features_chunk_task(missing, 0, np.zeros((1, 40, 40), np.uint8))
    assert not (tmp_path / "not-mounted").exists()


# ---------------------------------------------------------------------------
# Two local workers build exactly the serial database
# ---------------------------------------------------------------------------


def test_the_fixture_built_on_two_local_workers_is_the_serial_database(tmp_path, tiny_artifacts, tiny_config):
    """``tiny_artifacts`` was built by ``build_all`` with the default cluster: a LocalCluster of
    ``render.workers`` = 2 workers.  A serial build of the same inputs matches it array by array."""
    from colorglove.pipeline.cluster import parse_cluster
    from colorglove.pipeline.stages import features, render

    assert parse_cluster(None).kind == "local" and tiny_config["render"]["workers"] == 2
    serial = _inputs_folder(tmp_path, tiny_artifacts, "serial")
    render.run(tiny_config, serial, cluster="serial")
    features.run(tiny_config, serial, cluster="serial")
    for name in ("database.h5", "features.h5"):
        _assert_same_arrays(serial / name, tiny_artifacts / name)


def test_both_workers_of_local_2_share_the_work_and_build_the_same_arrays(tmp_path, tiny_artifacts, tiny_overrides,
                                                                          monkeypatch):
    from colorglove.pipeline import cluster
    from colorglove.pipeline.stages import features, render

    cfg = resolve("small", [*tiny_overrides, f"render.chunk={KILL_CHUNK}"])
    monkeypatch.setattr(features, "CHUNK", 24)  # 4 feature chunks (the split happens in this process)
    local = _inputs_folder(tmp_path, tiny_artifacts, "local", n=N_KILL_POSES)
    with cluster.Session("local:2", default_workers=1, platform=cfg["render"]["platform"]) as session:
        render.run(cfg, local, cluster=session)
        features.run(cfg, local, cluster=session)
        client = session.client()
        assert len(client.scheduler_info()["workers"]) == 2
        cloudpickle.register_pickle_by_value(sys.modules[__name__])  # _has_renderer runs on the workers
        # both workers rendered: each holds a renderer in its per-process state
        assert sorted(client.run(_has_renderer).values()) == [True, True]
    for name in ("database.h5", "features.h5"):
        _assert_same_arrays(local / name, tiny_artifacts / name, n=N_KILL_POSES)
    assert not (local / "database.h5.chunks").exists() and not (local / "features.h5.chunks").exists()


# ---------------------------------------------------------------------------
# A worker killed mid-stage
# ---------------------------------------------------------------------------


class _Transitions(SchedulerPlugin):
    """Scheduler plugin: every (key, start, finish) task transition, to see a task taken back."""

    name = "colorglove-test-transitions"

    def __init__(self):
        self.seen: list[tuple[str, str, str]] = []

    def transition(self, key, start, finish, *args, **kwargs):
        self.seen.append((str(key), start, finish))


def test_a_worker_killed_mid_render_has_its_chunk_redone(tmp_path, tiny_artifacts, tiny_overrides):
    from distributed import LocalCluster

    from colorglove.pipeline import cluster
    from colorglove.pipeline.stages import render

    cfg = resolve("small", [*tiny_overrides, f"render.chunk={KILL_CHUNK}"])
    folder = _inputs_folder(tmp_path, tiny_artifacts, "killed", n=N_KILL_POSES)
    plugin = _Transitions()
    lc = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      memory_limit=0, env=cluster.worker_env(cfg["render"]["platform"]))
    try:
        lc.scheduler.add_plugin(plugin)
        errors: list[BaseException] = []

        def build():
            try:
                render.run(cfg, folder, cluster=lc.scheduler_address)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
                errors.append(exc)

        t = threading.Thread(target=build)
        t.start()
        chunks = folder / "database.h5.chunks"
        killed_key = None
        deadline = time.monotonic() + 120
        # Once a chunk is saved (the renderers are warm), kill a worker inside its next chunk.
        while killed_key is None and time.monotonic() < deadline and t.is_alive():
            busy = [(addr, ws) for addr, ws in lc.scheduler.workers.items() if ws.processing]
            if list(chunks.glob("chunk_*[0-9].npz")) and busy:
                addr, ws = busy[0]
                killed_key = str(next(iter(ws.processing)).key)
                nanny = next(n for n in lc.workers.values() if n.worker_address == addr)
                os.kill(nanny.process.pid, signal.SIGKILL)
            time.sleep(0.01)
        t.join(timeout=300)
        assert not t.is_alive() and not errors, errors
    finally:
        lc.close()
    assert killed_key is not None and killed_key.startswith("render-")
    # the scheduler took the killed worker's chunk back and ran it again
    assert (killed_key, "processing", "released") in plugin.seen or \
        (killed_key, "processing", "waiting") in plugin.seen
    assert sum(1 for k, s, f in plugin.seen if k == killed_key and f == "processing") >= 2
    _assert_same_arrays(folder / "database.h5", tiny_artifacts / "database.h5", n=N_KILL_POSES)
    assert not (folder / "database.h5.chunks").exists()
