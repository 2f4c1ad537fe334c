"""Where the database build's chunked stages run: this process, a local Dask cluster, or a remote one.

``--cluster`` takes one of

* ``local`` / ``local:N``: a ``dask.distributed.LocalCluster`` of N spawned worker processes
  (``N`` defaults to ``render.workers``), one thread each, started for the stage and stopped
  after it; the default, and what a laptop or this project's 2-core machine uses;
* ``tcp://HOST:PORT`` (or ``tls://``): an existing Dask scheduler whose workers have this
  project installed, an offscreen GL (OSMesa or EGL) and the artifacts folder mounted at the
  same path (docs/cluster.md);
* ``serial``: every chunk in this process, one after the other, with no Dask at all (the
  reference build the distributed ones are tested against).

A stage hands ``map_chunks`` a task function and one argument tuple per chunk; each task writes
its chunk into the artifacts folder itself and returns only a small summary, so nothing large
travels back through the scheduler.  Dask reschedules the tasks of a worker that dies (its
chunk files are written under a temporary name and renamed, so a half-written chunk never
looks whole); the stage merges the chunk files in index order, so the result does not depend
on which worker rendered what or in which order they finished.

Worker processes keep their expensive state (the glove, the offscreen GL context and its
renderer) in a per-process cache (``worker_cached``), and every GL call of a worker runs on
one dedicated thread (``in_gl_thread``): an OSMesa/EGL context is current in one thread, and
a Dask worker may run tasks on any thread of its pool.
"""

from __future__ import annotations

import logging
import os
import re
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from colorglove.runtime.errors import ColorgloveError, ConfigError

log = logging.getLogger("colorglove")

#: What ``--cluster`` accepts, for error messages and --help.
CLUSTER_HELP = "local, local:N (N spawned workers), tcp://HOST:PORT (an existing Dask scheduler) or serial"

#: The most local workers one can ask for (the ``render.workers`` range).
MAX_LOCAL_WORKERS = 64

#: Seconds to wait for a remote scheduler to answer, and for it to have at least one worker.
CONNECT_TIMEOUT_S = 20.0

#: Environment of every worker, set before anything imports OpenGL or starts a thread pool:
#: one thread per worker process for llvmpipe (LP_NUM_THREADS=0 rasterizes in the calling
#: thread), OpenMP, OpenBLAS, MKL and numba, so N workers use N cores and no more.
WORKER_ENV = {
    "LP_NUM_THREADS": "0",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


class ClusterError(ColorgloveError):
    """The Dask cluster cannot be reached, has no workers, or lost a task's workers too often."""


@dataclass(frozen=True)
class ClusterSpec:
    """A parsed ``--cluster`` value: ``kind`` is ``local``, ``remote`` or ``serial``."""

    kind: str
    n_workers: int | None = None  # local only; None: render.workers
    address: str | None = None  # remote only

    def __str__(self) -> str:
        if self.kind == "local":
            return "local" if self.n_workers is None else f"local:{self.n_workers}"
        return self.address if self.kind == "remote" else "serial"


_ADDRESS = re.compile(r"^(tcp|tls)://([A-Za-z0-9_.\-]+|\[[0-9A-Fa-f:.]+\]):(\d{1,5})$")


def parse_cluster(text: str | ClusterSpec | None) -> ClusterSpec:
    """``--cluster`` text -> ``ClusterSpec``; ``None`` is ``local``.  A bad value is a ``ConfigError``."""
    if isinstance(text, ClusterSpec):
        return text
    if text is None:
        return ClusterSpec("local")
    s = str(text).strip()
    if s == "serial":
        return ClusterSpec("serial")
    if s == "local":
        return ClusterSpec("local")
    if s.startswith("local:"):
        n = s[len("local:"):]
        if not n.isdigit() or not 1 <= int(n) <= MAX_LOCAL_WORKERS:
            raise ConfigError(f"--cluster {s!r}: N in local:N must be an integer 1..{MAX_LOCAL_WORKERS}")
        return ClusterSpec("local", n_workers=int(n))
    m = _ADDRESS.match(s)
    if m:
        if not 1 <= int(m.group(3)) <= 65535:
            raise ConfigError(f"--cluster {s!r}: port must be 1..65535")
        return ClusterSpec("remote", address=s)
    raise ConfigError(f"--cluster {s!r} is not {CLUSTER_HELP}")


def worker_env(platform: str) -> dict[str, str]:
    """``WORKER_ENV`` plus the GL platform (``osmesa`` or ``egl``), which must precede any OpenGL import."""
    return dict(WORKER_ENV, PYOPENGL_PLATFORM=platform)


try:  # the plugin base class, when the build extra is installed (only clusters need it)
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - serial builds work without dask
    _WorkerPlugin = object


class _EnvPlugin(_WorkerPlugin):
    """Worker plugin: the worker environment, for workers this build did not start (a remote
    cluster's).  A variable the worker already has is kept: its operator chose it."""

    name = "colorglove-env"

    def __init__(self, env: dict[str, str]):
        self.env = dict(env)

    def setup(self, worker) -> None:  # noqa: ARG002 - the WorkerPlugin signature
        for k, v in self.env.items():
            os.environ.setdefault(k, v)


def _worker_code_version(modules: tuple[str, ...]) -> str:
    from colorglove.runtime.stamps import code_hash

    return code_hash(*modules)


class Session:
    """A build's connection to where its chunks run; connects on first use, ``close`` stops what it started.

    ``default_workers`` is N of a bare ``local``; ``platform`` the GL platform the workers set;
    ``code_modules`` the modules whose code every worker must share with this process (checked
    once per connection against each worker: a cluster running other code would silently
    build another database).
    """

    def __init__(self, spec: str | ClusterSpec | None, *, default_workers: int, platform: str,
                 code_modules: Sequence[str] = ()):
        self.spec = parse_cluster(spec)
        self.default_workers = int(default_workers)
        self.platform = platform
        self.code_modules = tuple(code_modules)
        self._client = None
        self._cluster = None

    @property
    def serial(self) -> bool:
        return self.spec.kind == "serial"

    def client(self):
        """The ``distributed.Client`` (started or connected now if need be); not for ``serial``."""
        if self._client is None:
            self._connect()
        return self._client

    def _connect(self) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # the build extra is missing
            raise ClusterError(f"--cluster {self.spec} needs dask.distributed (pip install 'dask[distributed]'): "
                               f"{exc}") from exc
        env = worker_env(self.platform)
        if not log.isEnabledFor(logging.DEBUG):
            # The scheduler and nannies of a local cluster log every connection at INFO into
            # this process's log; the build's own progress lines are what a user reads.
            for name in ("distributed", "tornado"):
                logging.getLogger(name).setLevel(logging.WARNING)
        if self.spec.kind == "local":
            n = self.spec.n_workers or self.default_workers
            log.info("starting a local Dask cluster of %d worker processes", n)
            # processes: one GL context and one GIL per worker.  memory_limit=0: no pausing or
            # killing of workers at a fraction of this machine's memory (today's behaviour).
            # env: set in every worker process the nanny (re)starts, before our code runs.
            try:
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                             dashboard_address=None, memory_limit=0, env=env,
                                             silence_logs=logging.ERROR)
            except (RuntimeError, OSError, TimeoutError) as exc:  # a worker that cannot start or connect
                raise ClusterError(f"cannot start a local Dask cluster of {n} workers: {exc} (run from a "
                                   "script? spawned workers re-import it: guard it with "
                                   "`if __name__ == '__main__':`)") from exc
            self._client = Client(self._cluster)
        else:
            log.info("connecting to the Dask scheduler at %s", self.spec.address)
            try:
                self._client = Client(self.spec.address, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise ClusterError(f"cannot reach a Dask scheduler at {self.spec.address}: {exc}") from exc
            try:
                self._client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
            except TimeoutError as exc:
                self.close()
                raise ClusterError(f"the Dask scheduler at {self.spec.address} has no workers "
                                   f"(waited {CONNECT_TIMEOUT_S:.0f} s)") from exc
        self._client.register_plugin(_EnvPlugin(env), name=_EnvPlugin.name)
        if self.code_modules:
            self._check_code()

    def _check_code(self) -> None:
        mine = _worker_code_version(self.code_modules)
        theirs = self._client.run(_worker_code_version, self.code_modules)
        other = sorted(w for w, h in theirs.items() if h != mine)
        if other:
            self.close()
            raise ClusterError(f"Dask workers {', '.join(other)} run other colorglove code than this process "
                               "(install the same version on every worker)")

    def close(self) -> None:
        """Disconnect; stop the local cluster if this session started it."""
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def session_for(cluster: str | ClusterSpec | Session | None, cfg, code_modules: Sequence[str] = ()):
    """``(session, owned)``: the caller's ``Session``, or a new one for a spec (``owned``: close it after)."""
    if isinstance(cluster, Session):
        return cluster, False
    return Session(cluster, default_workers=cfg["render"]["workers"], platform=cfg["render"]["platform"],
                   code_modules=code_modules), True


def map_chunks(session: Session, fn: Callable[..., Any], args: Sequence[tuple], *, name: str) -> Iterator[Any]:
    """``fn(*a)`` for every ``a`` in ``args``; yields the results as they finish (any order).

    Serial: in this process, in order.  Otherwise one Dask task per chunk (``name`` prefixes the
    task keys, for the dashboard); a task whose workers died more often than the scheduler's
    ``allowed-failures`` raises ``ClusterError``; an error raised by ``fn`` itself is re-raised
    as it is.  Closing the generator early cancels the tasks not started.
    """
    if session.serial:
        for a in args:
            yield fn(*a)
        return
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    client = session.client()
    # pure=False: a task's key must not collide with an identical chunk of an earlier run
    # that the scheduler still remembers; keys carry the stage name and chunk position.
    futures = [client.submit(fn, *a, key=f"{name}-{i}-{os.urandom(4).hex()}", pure=False, retries=0)
               for i, a in enumerate(args)]
    try:
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except KilledWorker as exc:
                raise ClusterError(f"{name}: a chunk's worker died repeatedly ({exc}); see the workers' logs") from exc
    finally:
        client.cancel([f for f in futures if not f.done()])


# -- worker side -------------------------------------------------------------

_CACHE: dict[str, Any] = {}
_CACHE_LOCK = threading.Lock()
_GL_EXECUTOR: ThreadPoolExecutor | None = None


def worker_cached(key: str, factory: Callable[[], Any]) -> Any:
    """This process's value for ``key``, made by ``factory()`` on first use (glove, renderer...)."""
    with _CACHE_LOCK:
        if key not in _CACHE:
            _CACHE[key] = factory()
        return _CACHE[key]


def in_gl_thread(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` on this process's one GL thread (created on first use), waiting for it.

    Every OpenGL call of a worker goes through here, so its one context is only ever current
    in one thread, however many threads the Dask worker runs tasks on.
    """
    global _GL_EXECUTOR
    with _CACHE_LOCK:
        if _GL_EXECUTOR is None:
            _GL_EXECUTOR = ThreadPoolExecutor(max_workers=1, thread_name_prefix="colorglove-gl")
    return _GL_EXECUTOR.submit(fn, *args).result()
