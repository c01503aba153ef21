"""Compiling the kernels a job will need ahead of time, in another process.

Numba compiles a kernel on its first call and caches the machine code on disk (``cache=True`` in
:mod:`spacetrees._config`), so only the first run on a machine pays for compilation, and it pays on
one core: compilation runs in the calling thread. A job that will use several structures (``spacetrees
demo``) starts :func:`start_background` first: a second process compiles the kernels of the same
structures in the reverse order while the job works through them in its own order, so each kernel is
compiled about once, on whichever core reaches it first, and the other process loads it from the disk
cache. With a warm cache the helper finds every kernel on disk and exits within a few seconds.

The helper uses a small scene of the same kind (triangles stored in the same precision, rays of the
same array types), so it compiles exactly the specialisations the job will call.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import multiprocessing
import os
import threading
import time

import numpy as np


#: The queries :func:`precompile` runs, each a separate job of :func:`precompile_jobs`.
QUERIES = ("intersect", "occluded", "occluder", "blocks", "count", "intersect_all")


def precompile(names, dtype="float32", every_query=False):
    """Compile (or load from the disk cache) every kernel that building structures ``names`` and
    rendering with them calls: the builder's, the ray set-up, the query kernel in every mode, hit
    packaging and the shadow cache's test.

    Parameters
    ----------
    names : sequence of str
        Structure names (see :func:`spacetrees.structures`).
    dtype : {"float32", "float64"}
        Storage precision the job will build with.
    every_query : bool
        Also ``count`` and ``intersect_all`` (the test suite's oracle check asks every query).
    """
    queries = QUERIES if every_query else QUERIES[:4]
    for name in names:
        for query in queries:
            precompile_query(name, dtype, query)


def precompile_query(name, dtype, query):
    """Compile (or load) the kernels of one query ``query`` (one of :data:`QUERIES`) of structure
    ``name`` built in ``dtype``, on the helper's camera and random rays (the structure's build kernels
    too, the first time)."""
    accel = _built(name, dtype)
    for origins, directions in _inputs()[1]:
        n = len(directions)
        if query == "intersect":
            accel.intersect(origins, directions)
            accel.intersect(origins, directions, stats=True)
        elif query == "occluded":
            accel.occluded(origins, directions, np.zeros(n), np.ones(n))
        elif query == "occluder":
            accel.occluder(origins, directions, np.zeros(n), np.ones(n))
        elif query == "blocks":
            hits = accel.intersect(origins, directions)
            accel.blocks(np.ascontiguousarray(np.broadcast_to(origins, directions.shape)), directions, hits.prim,
                         np.zeros(n), np.ones(n))
        elif query == "count":
            accel.count(origins, directions)
        elif query == "intersect_all":
            accel.intersect_all(origins, directions)
        else:
            raise ValueError(f"query must be one of {QUERIES}, got {query!r}")


@functools.lru_cache(maxsize=None)
def _built(name, dtype):
    from .accel import build

    return build(_inputs()[0], name, dtype=dtype)


@functools.lru_cache(maxsize=1)
def _inputs():
    """The helper's small scene and its two ray sets (camera rays, random rays)."""
    from .camera import Camera
    from .demo import demo_scene

    scene = demo_scene("stadium", triangles=2000)
    O, D = Camera.default_for(scene, 8, 8).rays()
    rng = np.random.default_rng(0)
    lo, hi = scene.bounds
    o = rng.uniform(lo, hi, (64, 3))
    d = rng.normal(size=(64, 3))
    return scene, ((O, D), (o, d))


def share(jobs, worker, workers):
    """``jobs`` in the order worker ``worker`` (of ``workers`` processes compiling the same list) takes
    them: the list rotated to start at the worker's own share, so that each job is compiled about once,
    by whichever process reaches it first, and the others load it from the disk cache.

    Parameters
    ----------
    jobs : list
        Work items, e.g. ``(structure, dtype)`` pairs for :func:`precompile_jobs`.
    worker, workers : int
        This process's index and the number of processes.

    Returns
    -------
    list
    """
    if workers <= 1:
        return list(jobs)
    k = len(jobs) * (worker % workers) // workers
    return list(jobs[k:]) + list(jobs[:k])


def precompile_jobs(jobs, every_query=True, lock_dir=None):
    """:func:`precompile_query` each query of each ``(structure, dtype)`` of ``jobs`` in turn.

    With ``lock_dir`` (several processes compiling the same list, each in its own order, see
    :func:`share`, after :func:`share_compiles` with the same folder), the processes compile different
    kernels at the same time instead of the same ones: each ``(structure, dtype, query)`` job is
    claimed with a non-blocking file lock in that folder, a job another process holds is skipped, and
    a job that reaches a kernel another process is compiling is put off (:class:`Busy`) and tried
    again after the others (by then that kernel is in the disk cache), until every job is done here or
    claimed elsewhere. Returns the number of jobs this process finished.
    """
    queries = QUERIES if every_query else QUERIES[:4]
    todo = [(name, dtype, query) for name, dtype in jobs for query in queries]
    if lock_dir is None:
        for job in todo:
            precompile_query(*job)
        return len(todo)
    ran = 0
    while todo:
        later = []
        progress = False
        _state.skip_busy = True
        try:
            for job in todo:
                with _file_lock(lock_dir, "job {} {} {}".format(*job), block=False) as mine:
                    if not mine:
                        continue  # another process is on it
                    try:
                        precompile_query(*job)
                        ran += 1
                        progress = True
                    except Busy:
                        later.append(job)
        finally:
            _state.skip_busy = False
        todo = later
        if todo and not progress:
            time.sleep(0.5)  # every job left waits for a kernel another process is compiling
    return ran


class Busy(RuntimeError):
    """A kernel that another process is compiling (raised only inside :func:`precompile_jobs`)."""


#: Per-thread state of :func:`share_compiles`: compile nesting depth, and whether a busy kernel at
#: depth 0 raises :class:`Busy` instead of waiting.
_state = threading.local()


@contextlib.contextmanager
def _file_lock(lock_dir, key, block=True):
    """Hold an exclusive ``flock`` on a file named after ``key`` in ``lock_dir`` (released when the
    block ends, or when the process dies); yields False, without waiting, where ``block`` is False
    and another process holds it. Where file locks are not available, yields True (no sharing)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield True
        return
    os.makedirs(lock_dir, exist_ok=True)
    path = os.path.join(lock_dir, hashlib.sha1(key.encode()).hexdigest() + ".lock")
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def share_compiles(lock_dir):
    """Make this process and every other one that calls this with the same ``lock_dir`` compile each
    cached kernel specialisation once between them: a compile (a Numba disk-cache miss) first takes a
    file lock named after the kernel and its argument types, then looks in the disk cache again, so a
    process that needs a kernel another one is compiling waits for it and loads it from the cache
    instead of compiling it too. Locks nest along the call graph (a kernel's callees are compiled
    inside its compile), which has no cycles, so they cannot deadlock. Inside :func:`precompile_jobs`,
    a kernel called from Python (not a callee) that another process is compiling raises :class:`Busy`
    instead of waiting.

    Patches :meth:`numba.core.dispatcher.Dispatcher.compile` (once per process; for the test suite's
    pytest-xdist workers, which all start compiling the same kernels at once).
    """
    from numba.core import dispatcher, sigutils
    from numba.core.caching import NullCache

    cls = dispatcher.Dispatcher
    if getattr(cls.compile, "_spacetrees_shared", False):
        return
    plain = cls.compile

    def compile(self, sig):
        args, _ = sigutils.normalize_signature(sig)
        if self.overloads.get(tuple(args)) is not None or isinstance(self._cache, NullCache):
            return plain(self, sig)
        f = self.py_func
        depth = getattr(_state, "depth", 0)
        wait = depth > 0 or not getattr(_state, "skip_busy", False)
        key = f"kernel {f.__module__}.{f.__qualname__} {args}"
        with _file_lock(lock_dir, key, block=wait) as mine:
            if not mine:
                raise Busy(key)
            _state.depth = depth + 1
            try:
                return plain(self, sig)  # (looks in the disk cache first)
            finally:
                _state.depth = depth

    compile._spacetrees_shared = True
    cls.compile = compile


def _child(names, dtype):  # pragma: no cover - runs in the helper process
    try:
        precompile(names, dtype)
    except Exception:  # the job compiles whatever the helper did not
        pass


def start_background(names, dtype="float32"):
    """Start :func:`precompile` of ``names`` (in that order) in a separate process; returns the
    process (call ``.join()`` or ``.terminate()`` on it when the job is done), or ``None`` when a
    process cannot be started."""
    try:
        ctx = multiprocessing.get_context("spawn")
        proc = ctx.Process(target=_child, args=(list(names), dtype), daemon=True)
        proc.start()
    except Exception:  # pragma: no cover - e.g. no multiprocessing on the platform
        return None
    return proc
