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

import functools
import multiprocessing

import numpy as np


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
    from .accel import build

    scene, ray_sets = _inputs()
    for name in names:
        accel = build(scene, name, dtype=dtype)
        for origins, directions in ray_sets:
            hits = accel.intersect(origins, directions)
            accel.intersect(origins, directions, stats=True)
            accel.occluded(origins, directions, np.zeros(len(directions)), np.ones(len(directions)))
            accel.occluder(origins, directions, np.zeros(len(directions)), np.ones(len(directions)))
            accel.blocks(np.ascontiguousarray(np.broadcast_to(origins, directions.shape)), directions, hits.prim,
                         np.zeros(len(directions)), np.ones(len(directions)))
            if every_query:
                accel.count(origins, directions)
                accel.intersect_all(origins, directions)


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


def precompile_jobs(jobs, every_query=True):
    """:func:`precompile` each ``(structure, dtype)`` of ``jobs`` in turn."""
    for name, dtype in jobs:
        precompile([name], dtype, every_query)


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
