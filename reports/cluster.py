"""Studies and ground truths on a Dask cluster (``--cluster ADDRESS``, ``Study(..., client=...)``).

Deployment: ``local:N`` starts a :class:`distributed.LocalCluster` of N worker *processes* on
127.0.0.1 (spawned, never forked after Dr.Jit is loaded), each with one task thread and Dr.Jit's
thread pool sized to its share of the cores (``FURPRT_JIT_THREADS`` in the worker's
environment); ``tcp://HOST:PORT`` (or ``tls://``) connects to an existing scheduler, so any
Dask deployment runs furprt (dask-jobqueue, dask-kubernetes, a cloud provider). Every worker
must run the client's furprt, Mitsuba and Dr.Jit (:func:`check_versions`).

The task graph of a study (:func:`run_configs`):

* **ground-truth passes**: each ground truth not in the client's cache is split into its
  ``groundtruth.passes`` passes (:func:`furprt.groundtruth.render.pass_sizes`), one task each on
  its own seed (:func:`furprt.groundtruth.render.pass_seed`); a pass returns its weighted
  moments, and the client merges them in pass order (:func:`furprt.groundtruth.render.merge_passes`),
  which gives the float64 sums of one unsplit render, to the last bit. One ground truth per
  cache key is ever rendered (the passes are keyed by it), however many states need it.
* **configuration tasks**: one per configuration, depending on its (scene, alpha)'s ground
  truths (sent once per state); a worker keeps the scene states (geometry, cell complex,
  views) it has built (:data:`STATE_SLOTS` of them) and reuses them for the next configuration
  of the same state. Each returns its row and relit image.

The client is the only writer of the results folder and of the cache (workers use a scratch
cache of their own), so the workers need no shared file system. A worker lost mid-study has its
tasks rerun by Dask elsewhere; a row is written only when its task's result reaches the client,
so the folder holds each configuration once. A task that raises is recorded as a row with
status ``failed: ERROR`` and the study goes on. A folder is held by one study run at a time
(:func:`study_lock`).
"""
from __future__ import annotations

import collections
import fcntl
import json
import os
import socket
import threading
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

from furprt.errors import EnvironmentProblem, FurprtError, InputError, ParameterError

__all__ = ["connect", "check_versions", "study_lock", "run_configs", "groundtruths_on", "row_differences",
           "inject_faults", "worker_info", "lock_path", "gt_pass_task", "config_task", "LOCK_NAME", "CORE_PACKAGES", "STATE_SLOTS",
           "DEFAULT_TIMEOUT_S", "VOLATILE_FIELDS"]

#: The packages whose versions a worker must share with the client (they change the numbers).
CORE_PACKAGES = ("furprt", "mitsuba", "drjit")
#: The lock file of a study folder ``DIR``: ``.DIR.furprt-study.lock`` beside it (not inside, so that moving
#: the folder aside, ``--new``, keeps it held).
LOCK_NAME = ".{name}.furprt-study.lock"
#: Scene states a worker keeps between configuration tasks.
STATE_SLOTS = 2
#: Seconds to wait for a scheduler (and for its first worker) before giving up.
DEFAULT_TIMEOUT_S = 20.0


#: Row fields that are not measurements of the configuration (when, where, timings: also every ``*_s``, ``*_ms``).
VOLATILE_FIELDS = frozenset({"timed_at", "study_folder", "wall_s", "machine", "commit"})


def row_differences(a, b) -> list:
    """Every difference between two sets of result rows, matched by row key: the rows one set lacks,
    and each field whose values differ, floats bit for bit (NaN equals NaN), the fields that are not
    measurements left out (:data:`VOLATILE_FIELDS`, timings ``*_s`` and ``*_ms``).

    Parameters
    ----------
    a, b : lists of rows (e.g. a study run in-process and on a cluster).

    Returns
    -------
    list of (key, field, value in a, value in b); field ``"<row>"`` for a row in one set only.

    Examples
    --------
    >>> row_differences([{"key": "k", "x": 1.0, "wall_s": 2.0}], [{"key": "k", "x": 1.0, "wall_s": 3.0}])
    []
    >>> row_differences([{"key": "k", "x": 1.0}], [{"key": "k", "x": 1.0000000000000002}, {"key": "j"}])
    [('j', '<row>', False, True), ('k', 'x', 1.0, 1.0000000000000002)]
    """
    import math
    A, B = {r["key"]: r for r in a}, {r["key"]: r for r in b}
    out = [(k, "<row>", k in A, k in B) for k in sorted(set(A) ^ set(B))]
    for k in sorted(set(A) & set(B)):
        for f in sorted(set(A[k]) | set(B[k])):
            if f in VOLATILE_FIELDS or f.endswith(("_s", "_ms")):
                continue
            x, y = A[k].get(f, "<missing>"), B[k].get(f, "<missing>")
            if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
                continue
            if x != y:
                out.append((k, f, x, y))
    return out


def _distributed():
    try:
        import distributed
    except ModuleNotFoundError:
        raise EnvironmentProblem("--cluster needs Dask's distributed scheduler: pip install 'furprt[cluster]'") from None
    return distributed


def connect(address: str, *, timeout: float = DEFAULT_TIMEOUT_S, progress: bool = False):
    """A Dask client for ``address``: ``local:N`` (a LocalCluster of N worker processes on
    127.0.0.1) or the address of a running scheduler (``tcp://HOST:PORT``, ``tls://...``).

    Parameters
    ----------
    address : ``local:N`` or a scheduler address.
    timeout : seconds to wait for the scheduler and for its first worker.
    progress : print the dashboard's address (stderr).

    Returns
    -------
    distributed.Client, connected, its workers' versions checked (:func:`check_versions`).
    ``client.close()`` also stops a LocalCluster started here.

    Raises
    ------
    ParameterError
        An address of neither form, or N < 1.
    EnvironmentProblem
        No scheduler answered within ``timeout`` (exit 3), no worker joined, or a worker's versions differ.

    Examples
    --------
    >>> connect("udp://x")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: --cluster 'udp://x': expected local:N (N worker processes on this machine) or a scheduler address tcp://HOST:PORT (or tls://HOST:PORT)
    """
    address = str(address)
    if address.startswith("local:"):
        n = address.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise ParameterError(f"--cluster {address!r}: expected local:N with N >= 1 worker processes")
        client = _local(int(n))
    elif address.startswith(("tcp://", "tls://")):
        client = _remote(address, timeout)
    else:
        raise ParameterError(f"--cluster {address!r}: expected local:N (N worker processes on this machine) or a "
                             f"scheduler address tcp://HOST:PORT (or tls://HOST:PORT)")
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError) as e:
        client.close()
        raise EnvironmentProblem(f"--cluster {address}: no worker joined the scheduler within {timeout:g} s ({e})",
                                 hint="start workers with `dask worker ADDRESS`") from None
    try:
        check_versions(client)
    except FurprtError:
        client.close()
        raise
    if progress:
        import sys
        print(f"furprt: cluster {address}: {len(client.scheduler_info()['workers'])} workers, dashboard "
              f"{client.dashboard_link}", file=sys.stderr)
    return client


def _local(n: int):
    import logging
    import dask
    distributed = _distributed()
    threads = max(1, (os.cpu_count() or 1) // n)
    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                                           env={"FURPRT_JIT_THREADS": str(threads)})
    client = distributed.Client(cluster)
    client._furprt_cluster = cluster                # closed with the client (below)
    close = client.close

    def close_both(*a, **k):
        close(*a, **k)
        cluster.close()
    client.close = close_both
    return client


def _remote(address: str, timeout: float):
    distributed = _distributed()
    try:
        return distributed.Client(address, timeout=timeout)
    except (OSError, TimeoutError) as e:
        raise EnvironmentProblem(f"--cluster {address}: no Dask scheduler answered within {timeout:g} s ({e})",
                                 hint="start one with `dask scheduler` (or your deployment's), or check the address "
                                      "and port") from None


def _worker_versions() -> dict:
    from furprt.provenance import versions
    return {k: versions().get(k) for k in CORE_PACKAGES}


def check_versions(client) -> dict:
    """Refuse workers whose furprt, Mitsuba or Dr.Jit differ from the client's.

    Parameters
    ----------
    client : distributed.Client

    Returns
    -------
    dict: the shared versions.

    Raises
    ------
    EnvironmentProblem
        Naming each differing worker with its versions and the client's.

    Examples
    --------
    >>> class Workers:                       # any object with Client.run's contract
    ...     def run(self, fn):
    ...         return {"tcp://10.0.0.2:4000": dict(fn(), drjit="0.0.0")}
    >>> check_versions(Workers())
    Traceback (most recent call last):
    ...
    furprt.errors.EnvironmentProblem: workers with other versions than the client's (...): tcp://10.0.0.2:4000: furprt ..., drjit 0.0.0
    """
    mine = _worker_versions()
    theirs = client.run(_worker_versions)
    bad = {w: v for w, v in theirs.items() if v != mine}
    if bad:
        raise EnvironmentProblem(
            "workers with other versions than the client's (" + ", ".join(f"{k} {v}" for k, v in mine.items()) + "): "
            + "; ".join(f"{w}: " + ", ".join(f"{k} {v.get(k)}" for k in CORE_PACKAGES) for w, v in bad.items()),
            hint="install the client's furprt, mitsuba and drjit on every worker (the numbers depend on them)")
    return mine


# ---------------------------------------------------------------------------------------------------------- the lock
_HELD: dict[str, int] = {}
_HELD_LOCK = threading.Lock()


def lock_path(folder) -> Path:
    """The lock file of study folder ``folder`` (:data:`LOCK_NAME`, beside it).

    Parameters
    ----------
    folder : str or path-like
        The study folder (``.`` and ``..`` are made absolute first).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> lock_path("out/st").as_posix()
    'out/.st.furprt-study.lock'
    """
    folder = Path(folder).absolute() if Path(folder).name in ("", ".", "..") else Path(folder)
    return folder.parent / LOCK_NAME.format(name=folder.name)


@contextmanager
def study_lock(folder):
    """Hold the study folder ``folder`` for this process (reentrant within it).

    An exclusive ``flock`` on ``.FOLDER.furprt-study.lock`` beside it, which also records the holder's pid,
    host and start time, removed when the run ends. The kernel drops the lock when its holder
    dies, so the file a killed client leaves behind never blocks the next run.

    Parameters
    ----------
    folder : the study folder (its parent is created if missing).

    Yields
    ------
    pathlib.Path
        The lock file, while held.

    Raises
    ------
    InputError
        Another live process holds the folder (names its pid, host and start).

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> with study_lock(d):
    ...     with study_lock(d):          # the same process may take it again
    ...         pass
    """
    path = lock_path(folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    key = str(path.resolve())
    with _HELD_LOCK:
        if key in _HELD:
            _HELD[key] += 1
            fd = None
        else:
            fd = _take(path)
            _HELD[key] = 1
    try:
        yield
    finally:
        with _HELD_LOCK:
            _HELD[key] -= 1
            if _HELD[key] == 0:
                del _HELD[key]
        if fd is not None:           # removed while still held: a finished run leaves no file behind
            try:
                path.unlink()
            except OSError:
                pass
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


def _take(path: Path) -> int:
    while True:
        fd = _try_take(path)
        try:                          # the file we locked is still the one at the path (not one removed meanwhile)
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    from furprt.provenance import utc_stamp
    os.ftruncate(fd, 0)
    os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": utc_stamp()}).encode())
    return fd


def _try_take(path: Path) -> int:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = json.loads(path.read_text() or "{}")
        except (OSError, ValueError):
            holder = {}
        os.close(fd)
        raise InputError(f"{path.parent / path.name[1:-len('.furprt-study.lock')]}: the study folder is in use by another furprt run (pid "
                         f"{holder.get('pid', '?')} on {holder.get('host', '?')}, since {holder.get('since', '?')})",
                         hint="wait for it to finish, or write to another folder (-o); a run that died leaves no "
                              f"lock behind (the kernel releases it), so {path.name} needs no deleting") from None
    return fd


# ------------------------------------------------------------------------------------------------ worker side
#: What a worker process keeps between its tasks: scene states and Mitsuba scenes (LRU).
_WORKER: dict = {"states": collections.OrderedDict(), "mscenes": collections.OrderedDict()}


def _lru(d: collections.OrderedDict, key, make, slots: int):
    if key in d:
        d.move_to_end(key)
        return d[key], True
    while len(d) >= slots:
        d.popitem(last=False)
    d[key] = make()
    return d[key], False


def _enter(env: dict) -> None:
    """At the start of every task: a scratch cache of the worker's own (when it is another process
    than the client: the client is the only writer of the cache), Mitsuba's variant set in this
    thread (Mitsuba keeps it per thread), Dr.Jit's threads (``env['threads']``, else
    ``FURPRT_JIT_THREADS``, else Dr.Jit's default)."""
    if os.getpid() != env.get("client_pid"):
        if "cache" not in _WORKER:
            try:
                from distributed import get_worker
                base = Path(get_worker().local_directory)
            except (ImportError, ValueError):
                import tempfile
                base = Path(tempfile.mkdtemp(prefix="furprt-worker-"))
            _WORKER["cache"] = str(base / "furprt-cache")
        os.environ["FURPRT_CACHE"] = _WORKER["cache"]
    from furprt.jit import VARIANT, dr, mi
    from furprt.jit_variants import set_mitsuba_variant
    if mi.variant() != VARIANT:
        set_mitsuba_variant(mi, VARIANT)
    n = env.get("threads") or os.environ.get("FURPRT_JIT_THREADS")
    if n:
        dr.set_thread_count(int(n))


def worker_info() -> dict:
    """What a worker process runs with (``client.run(worker_info)``): its pid, how it was started
    (the multiprocessing start method of its nanny), Dr.Jit's threads, Mitsuba's variant in this
    thread, the threads of its Dask worker, the ``FURPRT_JIT_THREADS`` it was given.

    Returns
    -------
    dict (``pid``, ``start_method``, ``nanny_start_method``, ``jit_threads``, ``variant``,
    ``task_threads``, ``FURPRT_JIT_THREADS``).

    Examples
    --------
    >>> sorted(worker_info())            # in the client's own process: no Dask worker
    ['FURPRT_JIT_THREADS', 'jit_threads', 'nanny_start_method', 'pid', 'start_method', 'task_threads', 'variant']
    """
    import multiprocessing
    from furprt.jit import dr, mi
    try:  # Examples: ``client.run(worker_info)`` -> {address: {"pid": ..., "start_method": "spawn", ...}}
        from distributed import get_worker
        nthreads = get_worker().nthreads
    except (ImportError, ValueError, AttributeError):
        nthreads = None
    import dask
    return {"pid": os.getpid(), "start_method": multiprocessing.get_start_method(allow_none=True),
            "nanny_start_method": dask.config.get("distributed.worker.multiprocessing-method", None),
            "jit_threads": dr.thread_count(), "variant": mi.variant(), "task_threads": nthreads,
            "FURPRT_JIT_THREADS": os.environ.get("FURPRT_JIT_THREADS")}


def inject_faults(keys) -> None:
    """Test-only, run on every worker (``client.run(inject_faults, keys)``): the configuration tasks
    of these row keys raise a RuntimeError (a task that fails is recorded, the study goes on).

    Parameters
    ----------
    keys : row keys (an empty list clears the faults).

    Returns
    -------
    None

    Examples
    --------
    >>> inject_faults(["0123456789abcdef"]); sorted(_WORKER["fail_keys"]); inject_faults([])
    ['0123456789abcdef']
    """
    _WORKER["fail_keys"] = set(keys)


def gt_pass_task(scene, mode: str, integrator: str, estimator, per: list, seed: int, index: int, env: dict) -> dict:
    """One ground-truth pass (a task): pass ``index`` of the pass sizes ``per``, on the sampler seed
    :func:`~furprt.groundtruth.render.pass_seed` ``(seed, index)``.

    Parameters
    ----------
    scene, mode, integrator, estimator : as for :func:`furprt.groundtruth.render_groundtruth`
        (the estimator resolved).
    per : the spp of every pass (:func:`~furprt.groundtruth.render.pass_sizes`).
    seed, index : the ground truth's seed and this pass's index.
    env : the client's pid and Dr.Jit threads (:func:`_enter`).

    Returns
    -------
    dict with ``index``, ``n`` (its spp), ``parts`` (weighted moments), ``time_s`` (the render) and
    ``build_s`` (the Mitsuba scene, 0 when the worker had it), as
    :func:`~furprt.groundtruth.render.merge_passes` takes them.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> sc = load_scene("sphere", {"camera.resolution": [4, 4]})
    >>> r = gt_pass_task(sc, "direct", "furprt", "select-nee", [1, 1], 0, 1, {"client_pid": __import__("os").getpid()})
    >>> r["index"], r["n"], r["parts"]["s1"].shape
    (1, 1, (4, 4, 3))
    """
    _enter(env)
    from furprt.groundtruth.render import MomentAccumulator, pass_seed
    from furprt.groundtruth.scene import build_mitsuba_scene
    t0 = time.perf_counter()
    mscene, _ = _lru(_WORKER["mscenes"], (scene.hash(), mode, integrator, estimator),
                     lambda: build_mitsuba_scene(scene, mode, per[0], integrator=integrator, estimator=estimator)[0], 2)
    build_s = time.perf_counter() - t0
    parts, dt = MomentAccumulator(mscene).render_pass(int(per[index]), pass_seed(seed, index))
    return {"index": int(index), "n": int(per[index]), "parts": parts, "time_s": dt, "build_s": build_s}


def config_task(study, token: str, gts: dict, cfg, max_bands: int, key: str, env: dict) -> dict:
    """One configuration (a task): its row (:func:`~furprt.reports.study.evaluate_config`, the
    provenance fields of :meth:`~furprt.reports.study.Study.row_fields`) and its relit image,
    on the worker's scene state of (scene, alpha), built from the ground truths ``gts`` when the
    worker has none (``state_s`` says how long that took, 0 on reuse).

    Parameters
    ----------
    study : the study as workers get it (no client); token : names the run (its states on a worker).
    gts : ``{mode: GroundTruth}`` of the configuration's (scene, alpha).
    cfg, max_bands, key : the configuration, the sweep's largest SH order, the row's key.
    env : the client's pid and Dr.Jit threads.

    Returns
    -------
    dict with ``key``, ``row``, ``image`` (None for an invalid configuration), ``state_s``,
    ``state_built`` and ``time_s``.

    Examples
    --------
    >>> # on a worker, through run_configs: client.submit(config_task, study, token, gts, cfg, 2, key, env)
    """
    _enter(env)
    if key in _WORKER.get("fail_keys", ()):
        raise RuntimeError(f"fault injected into configuration {key[:12]} (test)")
    from .evaluate import SceneState
    t = time.perf_counter()
    st, reused = _lru(_WORKER["states"], (token, cfg.scene, float(cfg.alpha)),
                      lambda: SceneState(study.evaluation, cfg, study.base_scene(cfg.scene), gts=gts), STATE_SLOTS)
    t0 = time.perf_counter()
    row, img = study.measure_row(st, cfg, max_bands)        # the in-process run's own measurement
    return {"key": key, "row": row, "image": img, "state_s": 0.0 if reused else t0 - t, "state_built": not reused,
            "time_s": time.perf_counter() - t0}


# ------------------------------------------------------------------------------------------------ client side
def _pickled_bytes(x) -> int:
    import pickle
    return len(pickle.dumps(x, protocol=5))


def _worker_copy(study):
    """The study as its workers get it: no client, no progress bars, no views (each worker builds its own)."""
    import copy
    lite = copy.copy(study)
    lite.client, lite.progress, lite._views = None, False, {}      # (the run's Settings reads these)
    return lite


class _GT:
    """One ground truth of the study (by cache key): cached, or its passes in flight."""

    def __init__(self, scene, mode, spp, seed=None, integrator=None, estimator=None):
        from furprt.groundtruth.render import check_request, gt_cache_key, pass_sizes
        from furprt.groundtruth.scene import resolve_estimator
        gt = scene.groundtruth
        mode = mode or gt.mode
        self.integrator = integrator or gt.integrator
        spp = gt.spp if spp is None else spp
        check_request(scene, mode, spp, self.integrator)
        self.scene, self.mode, self.spp = scene, mode, int(spp)
        self.seed = int(gt.seed if seed is None else seed)
        self.estimator = resolve_estimator(scene, mode, self.integrator, estimator)
        self.key = gt_cache_key(scene, mode, self.spp, self.seed, None, self.integrator, self.estimator)
        self.per = pass_sizes(scene, self.spp)
        self.parts, self.result, self.error = [], None, None

    def args(self, i: int, env: dict) -> tuple:
        return (self.scene, self.mode, self.integrator, self.estimator, self.per, self.seed, i, env)

    def finish(self, **kw):
        """Merge the passes in pass order and write the cache entry (the client is its only writer)."""
        from furprt.groundtruth.render import merge_passes, render_groundtruth
        self.result = render_groundtruth(self.scene, self.mode, self.spp, self.seed, integrator=self.integrator,
                                         estimator=self.estimator, moments=merge_passes(self.parts), **kw)
        self.parts = []

    def cached(self) -> bool:
        from furprt.cache import Cache
        from furprt.groundtruth.render import render_groundtruth
        if Cache("groundtruth").check(self.key) is None:
            return False
        self.result = render_groundtruth(self.scene, self.mode, self.spp, self.seed, integrator=self.integrator,
                                         estimator=self.estimator)
        return True


def _failed_row(study, cfg, key: str, error: str) -> dict:
    from furprt.provenance import utc_stamp
    from .columns import ROW_FORMAT
    return dict(cfg.as_dict(), status=f"failed: {error}", key=key, row_format=ROW_FORMAT,
                study_folder=str(study.out.resolve()), timed_at=utc_stamp())


def _error_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}".strip().replace("\n", " ")[:500]


def run_configs(study, todo, max_bands: dict, record, *, bar=None) -> dict:
    """Measure the configurations ``todo`` of ``study`` on ``study.client``'s cluster (the task graph of
    the module docstring); each row reaches ``record(row, image)`` on the client as its task finishes.

    Parameters
    ----------
    study : the :class:`~furprt.reports.study.Study` (its ``client`` set).
    todo : the configurations to measure (not yet in the folder).
    max_bands : the sweep's largest SH order per scene.
    record : ``record(row, image or None)``, the folder's writer (:meth:`Study.run`).
    bar : a tqdm bar of the study (its total grows by the ground-truth passes).

    Returns
    -------
    dict: the cluster's address, workers, and per task kind (``gt_pass``, ``config``) the number of
    tasks, their compute seconds (``time_s``; ``setup_s``: building Mitsuba scenes or scene states
    on the workers) and the bytes of their results (pickled), the bytes sent to the workers once
    (``sent_bytes``: the study, inside every configuration task; each state's ground truths, once,
    before Dask copies them to each worker that needs them; pickled), the scene states the workers built (``states_built``: at most workers x
    states when each keeps its own), and the ground truths found in the cache; recorded in the run's
    history entry.

    Examples
    --------
    >>> # through Study.run: furprt.Study(..., client=connect("local:2")).run() hands its configurations here
    """
    graph = _StudyGraph(study, max_bands, record, bar)
    if todo:
        graph.run(todo)
    return graph.stats


class _StudyGraph:
    """The task graph of one :func:`run_configs` call: its ground truths, states and futures."""

    def __init__(self, study, max_bands, record, bar):
        from distributed import as_completed
        client = self.client = study.client
        check_versions(client)                  # a client given through the API is checked too
        self.study, self.max_bands, self.record, self.bar = study, max_bands, record, bar
        self.env = {"client_pid": os.getpid(), "threads": study.jit_threads}
        self.stats = {"address": client.scheduler.address, "workers": len(client.scheduler_info()["workers"]),
                      "dashboard": client.dashboard_link, "gt_cached": 0, "states_built": 0,
                      "sent_bytes": {"study": 0, "groundtruths": 0},
                      "tasks": {k: {"n": 0, "time_s": 0.0, "setup_s": 0.0, "result_bytes": 0, "failed": 0}
                                for k in ("gt_pass", "config")}}
        # the study travels inside every configuration task (a few KB): each worker unpickles its own copy,
        # which its scene states then fill with views; a scattered object so filled could not be sent on
        self.lite = _worker_copy(study)
        self.stats["sent_bytes"]["study"] = _pickled_bytes(self.lite)
        self.token = uuid.uuid4().hex
        self.gts, self.need, self.meta, self.ac = {}, {}, {}, as_completed()
        self.states, self.submitted = collections.OrderedDict(), set()

    def run(self, todo) -> None:
        st = self.study
        if st.progress:
            import sys
            print(f"furprt: study on {self.stats['address']} ({self.stats['workers']} workers), dashboard "
                  f"{self.stats['dashboard']}", file=sys.stderr)
        for cfg in sorted(todo, key=lambda c: (c.scene, c.alpha, c.pixel_samples, c.tau, c.samples, c.subset,
                                               c.transfer_at, c.poly_order)):
            self.states.setdefault((cfg.scene, float(cfg.alpha)), []).append(cfg)
        for sk, cfgs in self.states.items():
            scene = cfgs[0].scene_for(st.base_scene(cfgs[0].scene))
            self.need[sk] = {m: self._groundtruth(scene, m) for m in st.modes}
        self._submit_ready()
        for f in self.ac:
            self._done(f)

    def _groundtruth(self, scene, mode) -> str:
        """The cache key of a state's ground truth; its passes submitted unless cached or already asked for."""
        g = _GT(scene, mode, self.study.gt_spp or scene.groundtruth.spp)
        if g.key in self.gts:
            return g.key
        self.gts[g.key] = g
        if g.cached():
            self.stats["gt_cached"] += 1
            return g.key
        for i in range(len(g.per)):
            f = self.client.submit(gt_pass_task, *g.args(i, self.env), key=f"furprt-gtpass-{g.key}-{i}", priority=10)
            self.meta[f.key] = ("gt_pass", g.key)
            self.ac.add(f)
        if self.bar is not None:
            self.bar.total += len(g.per)
            self.bar.refresh()
        return g.key

    def _submit_ready(self) -> None:
        """Submit the configurations of every state whose ground truths are all there (or record them failed)."""
        from . import layout
        from . import metrics as M
        from .config import Config
        st, gts = self.study, self.gts
        for sk, keys in self.need.items():
            if sk in self.submitted or any(gts[k].result is None and gts[k].error is None for k in keys.values()):
                continue
            self.submitted.add(sk)
            errors = [gts[k].error for k in keys.values() if gts[k].error]
            if errors:
                for cfg in self.states[sk]:
                    self.record(_failed_row(st, cfg, cfg.key(*st.context(cfg)), errors[0]), None)
                continue
            d = {m: gts[k].result for m, k in keys.items()}
            _save_gt_images_of(st, self.states[sk][0], d, layout, M, Config)
            self.stats["sent_bytes"]["groundtruths"] += _pickled_bytes(d)
            [gf] = self.client.scatter([d], broadcast=True, hash=False)   # a lost worker loses no copy
            for cfg in self.states[sk]:
                key = cfg.key(*st.context(cfg))
                f = self.client.submit(config_task, self.lite, self.token, gf, cfg, self.max_bands[cfg.scene], key,
                                       self.env, key=f"furprt-config-{key}")
                self.meta[f.key] = ("config", (cfg, key))
                self.ac.add(f)

    def _done(self, f) -> None:
        """A finished task: its row recorded, or its pass merged; an error recorded as the task's."""
        kind, what = self.meta.pop(f.key)
        s = self.stats["tasks"][kind]
        try:
            res = f.result()
        except Exception as e:                   # noqa: BLE001 - any task error is recorded, the study goes on
            s["failed"] += 1
            f.release()
            if kind == "config":
                self.record(_failed_row(self.study, *what, _error_text(e)), None)
            elif self.gts[what].error is None:
                self.gts[what].error = f"ground truth {self.gts[what].mode} (pass task): {_error_text(e)}"
                self._submit_ready()
            return
        f.release()
        s["n"] += 1
        s["time_s"] += float(res["time_s"])
        s["setup_s"] += float(res.get("state_s", res.get("build_s", 0.0)))
        s["result_bytes"] += _pickled_bytes(res)
        if kind == "config":
            self.stats["states_built"] += int(bool(res.get("state_built", False)))
            s["image_bytes"] = s.get("image_bytes", 0) + _pickled_bytes(res.get("image"))
            self.record(res["row"], res["image"])
            return
        g = self.gts[what]
        if g.error is None:
            g.parts.append(res)
            if self.bar is not None:
                self.bar.update(1)
            if len(g.parts) == len(g.per):
                g.finish()
                self._submit_ready()


def _save_gt_images_of(study, cfg, gts: dict, layout, M, Config) -> None:
    """The ground-truth images of a state in the study folder, under its ground-truth hash, as
    the in-process run saves them (:class:`~furprt.reports.study.SceneState`)."""
    from .evaluate import SceneState
    scene = cfg.scene_for(study.base_scene(cfg.scene))
    h = SceneState.gt_hash_of(scene, gts[study.modes[0]])
    for m, gt in gts.items():
        p = layout.gt_image(study.out, h, m)
        if layout.load_image(p) is None:
            layout.save_image(p, M.Image(gt.mean, gt.variance, gt.variance_lum, gt.coverage,
                                         dof=max(int(gt.spp) - 1, 1)))


def groundtruths_on(client, items, *, refresh: bool = False, progress: bool = False, out_dir=None) -> list:
    """Ground truths rendered on ``client``'s cluster, their passes as parallel tasks, merged on the
    client and written to its cache (entries already there are read, unless ``refresh``).

    Parameters
    ----------
    client : distributed.Client
    items : list of dict, each the arguments of one :func:`furprt.groundtruth.render_groundtruth`
        (``scene``, and optionally ``mode``, ``spp``, ``seed``, ``integrator``, ``estimator``).
    refresh : render again even when cached.
    progress : a progress bar over the passes.
    out_dir : also copy the EXR files there (as ``render_groundtruth(out_dir=...)``).

    Returns
    -------
    list of :class:`~furprt.groundtruth.GroundTruth`, in the order of ``items``; each equal to
    the one ``render_groundtruth`` renders in one process (same cache key, same numbers).

    Raises
    ------
    FurprtError
        A pass task raised one (the first such error); other exceptions pass through.

    Examples
    --------
    >>> client = connect("local:2")                                    # doctest: +SKIP
    >>> from furprt.model.spec import load_scene
    >>> [gt] = groundtruths_on(client, [{"scene": load_scene("sphere"), "spp": 64}])   # doctest: +SKIP
    >>> gt.spp                                                          # doctest: +SKIP
    64
    """
    from distributed import as_completed
    check_versions(client)
    env = {"client_pid": os.getpid(), "threads": None}
    gts = [_GT(it["scene"], it.get("mode"), it.get("spp"), it.get("seed"), it.get("integrator"), it.get("estimator"))
           for it in items]
    todo, futures = {}, []
    for g in gts:
        if g.key in todo or (not refresh and g.cached()):
            continue
        todo[g.key] = g
        futures += [client.submit(gt_pass_task, *g.args(i, env), key=f"furprt-gtpass-{g.key}-{i}", priority=10)
                    for i in range(len(g.per))]
    bar = None
    if progress and futures:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(futures), desc="ground-truth passes (cluster)", unit="pass", leave=False)
    for f in as_completed(futures):
        g = todo[f.key.split("-")[2]]
        g.parts.append(f.result())
        if len(g.parts) == len(g.per):
            g.finish(refresh=refresh)
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    return [_result(todo.get(g.key, g), out_dir) for g in gts]


def _result(g: _GT, out_dir):
    """A ground truth's result, its files also copied to ``out_dir`` (when given)."""
    if out_dir is None:
        return g.result
    from furprt.groundtruth.render import render_groundtruth
    r = render_groundtruth(g.scene, g.mode, g.spp, g.seed, integrator=g.integrator, estimator=g.estimator,
                           out_dir=out_dir)
    r.cache_hit = g.result.cache_hit          # rendered now on the cluster, or found in the cache before
    return r
