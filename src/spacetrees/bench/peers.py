"""Adapters for the peer ray tracers that ``spacetrees bench`` measures against: Embree and Open3D.

Both are optional (``pip install -e ".[bench]"``) and imported lazily: :func:`peer` returns an
adapter whose ``available`` is False, with the reason, when the library cannot be imported (Open3D
needs the system library ``libusb-1.0-0`` to import on Debian/Ubuntu).

* **Embree** through ``embreex`` (Intel Embree 4, binary BVH of high build quality). ``EmbreeScene.run``
  traces its rays one by one with ``rtcIntersect1`` / ``rtcOccluded1`` in a single thread and holds the
  GIL (measured: two Python threads give no speed-up), so the bench also runs it in several *processes*
  (:func:`embree_multiprocess`), each with its own copy of the scene and a share of the rays, started
  together behind a barrier: that is Embree's throughput with that many cores. Embree commits (builds)
  its scene lazily on the first ``run``; build time is construction plus a one-ray run.
* **Open3D** ``RaycastingScene`` (Embree 3/4 inside, with its own TBB thread pool); ``nthreads`` is
  honoured by the constructor (build) and by ``cast_rays`` / ``test_occlusions``.

Every adapter takes float32 geometry and float32 rays (the caller rounds them) and returns hit
distances as float64 (``inf`` on a miss) and scene triangle ids as int64 (``-1`` on a miss).
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np

PEERS = ("embree", "open3d")


def clock():
    """A monotonic clock shared by all processes of the machine (``CLOCK_MONOTONIC``)."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


class _Peer:
    NAME = "peer"

    def __init__(self):
        self.available = False
        self.reason = None
        self.version = None
        try:
            self._import()
            self.available = True
        except Exception as exc:  # ImportError, OSError (missing shared library), ...
            self.reason = f"{type(exc).__name__}: {exc}".splitlines()[0]

    def _import(self):  # pragma: no cover - abstract
        raise NotImplementedError


class Embree(_Peer):
    """Embree 4 through ``embreex`` (one thread per ``run`` call)."""

    NAME = "embree"

    def _import(self):
        from importlib.metadata import version

        from embreex import rtcore_scene  # noqa: F401
        from embreex.mesh_construction import TriangleMesh  # noqa: F401

        self.version = version("embreex")

    def build(self, tris):
        """Build over ``tris`` ((m, 3, 3) float32); returns seconds (construction + commit via a 1-ray run)."""
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        tris = np.ascontiguousarray(tris, np.float32)
        t0 = time.perf_counter()
        scene = rtcs.EmbreeScene()
        self._mesh = TriangleMesh(scene, tris)
        scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32), output=1)
        seconds = time.perf_counter() - t0
        self.scene = scene
        return seconds

    def closest(self, O, D):
        """Closest hits of float32 rays: ``(t float64 with inf on a miss, prim int64 with -1 on a miss)``."""
        r = self.scene.run(O, D, output=1)
        prim = r["primID"].astype(np.int64)
        t = r["tfar"].astype(np.float64)
        t[prim < 0] = np.inf
        return t, prim

    def occluded(self, O, D, tmax):
        """Any hit in ``[0, tmax]`` ((n,) float32) per ray, as a bool array."""
        return self.scene.run(O, D, dists=np.array(tmax, np.float32, copy=True), query="OCCLUDED") == 0

    def closest_threads(self, O, D, threads):
        """Seconds to trace with ``threads`` Python threads, each ``run`` over a contiguous share."""
        return _python_threads(lambda a, b: self.scene.run(O[a:b], D[a:b], output=1), len(O), threads)


class Open3D(_Peer):
    """Open3D's ``RaycastingScene`` (Embree inside; ``nthreads`` for build and queries)."""

    NAME = "open3d"

    def _import(self):
        import open3d

        self.version = open3d.__version__

    def build(self, vertices, faces, threads):
        """Build over float32 ``vertices`` (n, 3) and ``faces`` (m, 3); seconds (add + a 1-ray cast)."""
        import open3d as o3d

        v = o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32))
        f = o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32))
        t0 = time.perf_counter()
        scene = o3d.t.geometry.RaycastingScene(nthreads=int(threads))
        scene.add_triangles(v, f)
        scene.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 1, 1, 1]], np.float32)), nthreads=int(threads))
        seconds = time.perf_counter() - t0
        self.scene = scene
        self.threads = int(threads)
        return seconds

    @staticmethod
    def rays(O, D):
        """The (n, 6) float32 Open3D ray tensor of float32 ``O, D``."""
        import open3d as o3d

        return o3d.core.Tensor(np.ascontiguousarray(np.concatenate([O, D], axis=1), np.float32))

    def closest(self, R):
        r = self.scene.cast_rays(R, nthreads=self.threads)
        t = r["t_hit"].numpy().astype(np.float64)
        prim = r["primitive_ids"].numpy().astype(np.int64)
        miss = ~np.isfinite(t)
        prim[miss] = -1
        t[miss] = np.inf
        return t, prim

    def occluded(self, R, tmax):
        return self.scene.test_occlusions(R, tnear=0.0, tfar=float(tmax), nthreads=self.threads).numpy().astype(bool)


def peer(name):
    """A fresh adapter for peer ``name`` (one of :data:`PEERS`)."""
    if name == "embree":
        return Embree()
    if name == "open3d":
        return Open3D()
    raise ValueError(f"unknown peer {name!r}; valid peers: {', '.join(PEERS)}")


def _python_threads(work, n, threads):
    bounds = np.linspace(0, n, threads + 1).astype(int)
    workers = [threading.Thread(target=work, args=(int(bounds[k]), int(bounds[k + 1]))) for k in range(threads)]
    t0 = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------------------- processes
def _embree_worker(folder, jobs, part, parts, repeats, barrier, queue):
    """Child process: build the scene, then time its share of each job, in step with the others."""
    try:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        tris = np.load(os.path.join(folder, "tris.npy"))
        scene = rtcs.EmbreeScene()
        _mesh = TriangleMesh(scene, tris)  # noqa: F841 (kept alive with the scene)
        scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32), output=1)
        records = []
        for name, query in jobs:
            O = np.load(os.path.join(folder, f"{name}_O.npy"), mmap_mode="r")
            D = np.load(os.path.join(folder, f"{name}_D.npy"), mmap_mode="r")
            b = np.linspace(0, len(O), parts + 1).astype(int)
            O = np.ascontiguousarray(O[b[part]:b[part + 1]])
            D = np.ascontiguousarray(D[b[part]:b[part + 1]])
            tmax = None
            if query == "OCCLUDED":
                T = np.load(os.path.join(folder, f"{name}_T.npy"), mmap_mode="r")
                tmax = np.ascontiguousarray(T[b[part]:b[part + 1]])
            def once():
                if query == "OCCLUDED":
                    scene.run(O, D, dists=tmax.copy(), query="OCCLUDED")
                else:
                    scene.run(O, D, output=1)

            once()  # one untimed full-size run, as for every peer (caches, the allocator's mmap threshold)
            for _ in range(repeats):
                barrier.wait(timeout=600)
                start = clock()
                once()
                records.append((name, start, clock()))
        queue.put((part, records, None))
    except Exception as exc:  # reported to the parent, never raised in the child
        try:
            barrier.abort()
        except Exception:
            pass
        queue.put((part, [], f"{type(exc).__name__}: {exc}"))


def embree_multiprocess(tris, ray_sets, processes, repeats, timeout=900):
    """Embree's throughput with ``processes`` cores: one single-threaded Embree scene per process.

    Parameters
    ----------
    tris : (m, 3, 3) float32
        Triangles.
    ray_sets : dict
        ``name -> (O, D, tmax or None)`` float32 rays; ``tmax`` given means an occlusion query.
    processes, repeats : int
    timeout : float
        Seconds to wait for the children.

    Returns
    -------
    dict
        ``name -> list of wall seconds`` (one per repeat, from the first start to the last end),
        or raises ``RuntimeError`` with the children's reason.
    """
    import multiprocessing as mp
    import tempfile

    ctx = mp.get_context("spawn")  # no fork: the parent holds TBB / OpenMP thread pools
    with tempfile.TemporaryDirectory(prefix="spacetrees-embree-") as folder:
        np.save(os.path.join(folder, "tris.npy"), np.ascontiguousarray(tris, np.float32))
        jobs = []
        for name, (O, D, T) in ray_sets.items():
            np.save(os.path.join(folder, f"{name}_O.npy"), np.ascontiguousarray(O, np.float32))
            np.save(os.path.join(folder, f"{name}_D.npy"), np.ascontiguousarray(D, np.float32))
            if T is not None:
                np.save(os.path.join(folder, f"{name}_T.npy"), np.ascontiguousarray(T, np.float32))
            jobs.append((name, "INTERSECT" if T is None else "OCCLUDED"))
        barrier = ctx.Barrier(processes)
        queue = ctx.Queue()
        children = [
            ctx.Process(target=_embree_worker, args=(folder, jobs, k, processes, repeats, barrier, queue), daemon=True)
            for k in range(processes)
        ]
        for c in children:
            c.start()
        results, errors = {}, []
        deadline = time.monotonic() + timeout
        try:
            while len(results) < processes:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError(f"embree processes did not finish in {timeout} s")
                try:
                    part, records, error = queue.get(timeout=min(left, 5.0))
                except Exception:
                    if not any(c.is_alive() for c in children) and queue.empty():
                        raise RuntimeError("embree processes exited without a result") from None
                    continue
                results[part] = records
                if error:
                    errors.append(error)
        finally:
            for c in children:
                c.join(timeout=10)
                if c.is_alive():
                    c.terminate()
                    c.join()
    if errors:
        raise RuntimeError("; ".join(sorted(set(errors))))
    out = {}
    for name, _ in jobs:
        per = [[(s, e) for n, s, e in results[p] if n == name] for p in range(processes)]
        out[name] = [max(r[k][1] for r in per) - min(r[k][0] for r in per) for k in range(repeats)]
    return out
