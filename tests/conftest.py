"""Shared fixtures: procedural scenes, real meshes (skipped where absent), ray sets and the oracle check."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import spacetrees as st

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("SPACETREES_MESHES", ROOT.parent / "shared" / "meshes"))
if "SPACETREES_MESHES" not in os.environ and not MESHES.exists() and Path("/work/shared/meshes").exists():
    MESHES = Path("/work/shared/meshes")  # (a git worktree elsewhere: the project's shared meshes)

#: Every ray structure except the oracle itself.
STRUCTURES = [s for s in st.structures() if s != "brute"]
DTYPES = ["float32", "float64"]
RTOL = {"float32": 1e-5, "float64": 1e-12}


def mesh_path(name):
    path = MESHES / name
    if not path.exists():
        pytest.skip(f"real mesh {name} not found in {MESHES} (set SPACETREES_MESHES to its folder)")
    return path


def random_rays(scene, n, seed=0, pad=0.2):
    """Origins uniform in the (padded) bounds, directions uniform on the sphere."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    ext = np.maximum(hi - lo, 1e-3)
    o = rng.uniform(lo - pad * ext, hi + pad * ext, (n, 3))
    d = rng.normal(size=(n, 3))
    return o, d


def aimed_rays(scene, n, seed=0, kind="vertex"):
    """Rays aimed exactly at vertices or edge midpoints, crossing the surface there (t = 1 at the target).

    Each ray comes from within 30 degrees of the mean normal at the target and is kept only when it
    arrives strictly in front of *every* triangle around the target (all faces of the vertex's fan,
    or both faces of the edge): it then crosses the surface transversally, so on a closed mesh it
    must hit at some ``t <= 1``. (A ray that only grazes a ridge or a convex vertex may legitimately
    miss after rounding; those are not generated.)
    """
    rng = np.random.default_rng(seed)
    faces = scene.faces
    v = scene.vertices
    fn = scene.normals()
    order = np.argsort(faces.reshape(-1), kind="stable")
    owner = order // 3
    starts = np.searchsorted(faces.reshape(-1)[order], np.arange(len(v) + 1))
    origins, dirs = [], []
    lo, hi = scene.bounds
    dist = 0.25 * np.linalg.norm(hi - lo)
    while len(origins) < n:
        fid = int(rng.integers(0, len(faces)))
        a, b = faces[fid, 0], faces[fid, 1]
        fan_a = owner[starts[a]:starts[a + 1]]
        if kind == "vertex":
            target = v[a]
            around = fan_a
        else:
            target = 0.5 * (v[a] + v[b])
            fan_b = set(owner[starts[b]:starts[b + 1]].tolist())
            around = np.array([f for f in fan_a if f in fan_b])
        normals = fn[around]
        mean = normals.sum(axis=0)
        if not np.linalg.norm(mean) > 0:
            continue
        back = mean / np.linalg.norm(mean) + 0.5 * _unit(rng)
        back /= np.linalg.norm(back)
        if not np.all(normals @ back > 1e-3):  # not strictly in front of every face around the target
            continue
        origin = target + dist * back
        origins.append(origin)
        dirs.append(target - origin)
    o = np.array(origins)
    return o, np.array(dirs)


def _unit(rng):
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def axis_rays(scene, n_side=6):
    """Axis-parallel rays with +0.0 and -0.0 in the other components, from a lattice of origins."""
    lo, hi = scene.bounds
    g = np.linspace(0, 1, n_side)
    pts = lo + (hi - lo) * np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    dirs = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            for z in (0.0, -0.0):
                d = np.full(3, z)
                d[axis] = sign
                dirs.append(d)
    dirs = np.array(dirs)
    o = np.repeat(pts, len(dirs), axis=0)
    d = np.tile(dirs, (len(pts), 1))
    return o, d


def assert_agree(accel, oracle, o, d, tmin=0.0, tmax=np.inf, rtol=1e-5, what="rays", tie_rtol=0.0):
    """Every query of ``accel`` agrees with the brute-force ``oracle`` on these rays.

    A different closest triangle is accepted only at exactly the oracle's distance, or, with
    ``tie_rtol > 0`` (a structure that transforms the rays, such as instances, rounds differently),
    where the distances agree within ``tie_rtol`` and the oracle hits that triangle too at that
    distance (a ray through a shared edge or vertex)."""
    h = accel.intersect(o, d, tmin, tmax)
    g = oracle.intersect(o, d, tmin, tmax)
    miss = np.flatnonzero(h.hit != g.hit)
    assert miss.size == 0, f"{accel.NAME}: hit/miss differs on {miss.size} {what} (first {miss[:5]})"
    both = g.hit
    np.testing.assert_allclose(h.t[both], g.t[both], rtol=rtol, atol=0, err_msg=f"{accel.NAME} t on {what}")
    diff = both & (h.prim != g.prim)
    if diff.any() and tie_rtol == 0.0:  # a different triangle is only acceptable at exactly the same distance
        np.testing.assert_array_equal(h.t[diff], g.t[diff])
    elif diff.any():
        rows = np.flatnonzero(diff)
        np.testing.assert_allclose(h.t[rows], g.t[rows], rtol=tie_rtol, atol=0)
        lo = np.broadcast_to(np.asarray(tmin, float), (len(o),))[rows]
        hi = np.broadcast_to(np.asarray(tmax, float), (len(o),))[rows]
        ties = oracle.intersect_all(o[rows], d[rows], lo, hi)
        for k, r in enumerate(rows):
            on = (ties.ray == k) & (ties.prim == h.prim[r])
            assert on.any() and np.allclose(ties.t[on], g.t[r], rtol=tie_rtol, atol=0), \
                f"{accel.NAME}: ray {r} hits triangle {h.prim[r]}, which the oracle does not hit at t = {g.t[r]}"
    occ = accel.occluded(o, d, tmin, tmax)
    np.testing.assert_array_equal(occ, oracle.occluded(o, d, tmin, tmax), err_msg=f"{accel.NAME} occluded on {what}")
    cnt = accel.count(o, d, tmin, tmax)
    np.testing.assert_array_equal(cnt, oracle.count(o, d, tmin, tmax), err_msg=f"{accel.NAME} count on {what}")
    a = accel.intersect_all(o, d, tmin, tmax)
    b = oracle.intersect_all(o, d, tmin, tmax)
    np.testing.assert_array_equal(a.ray, b.ray, err_msg=f"{accel.NAME} intersect_all rays on {what}")
    key_a = np.lexsort((a.prim, a.ray))
    key_b = np.lexsort((b.prim, b.ray))
    np.testing.assert_array_equal(a.prim[key_a], b.prim[key_b], err_msg=f"{accel.NAME} intersect_all prims on {what}")
    np.testing.assert_allclose(a.t[key_a], b.t[key_b], rtol=rtol, atol=0)
    # sorted by ray then t
    if a.t.size:
        same = a.ray[1:] == a.ray[:-1]
        assert np.all(a.t[1:][same] >= a.t[:-1][same]), f"{accel.NAME} intersect_all not sorted by t"
    # every triangle at most once per ray
    pairs = a.ray * (accel.scene.n_triangles + 1) + a.prim
    assert len(np.unique(pairs)) == len(pairs), f"{accel.NAME} intersect_all lists a triangle twice"
    return h


_SCENES = {
    "stadium": lambda: st.demo_scene("stadium", triangles=3000),
    "uniform": lambda: st.demo_scene("uniform", objects=125),
    "soup": lambda: st.demo_scene("soup", triangles=2000, size=0.05),
    "sphere": lambda: st.demo_scene("sphere", triangles=1280),
    "cornell": lambda: st.demo_scene("cornell"),
}
_CACHE = {}


def scene_by_name(name):
    if name not in _CACHE:
        _CACHE[name] = _SCENES[name]()
    return _CACHE[name]


_BUILT = {}


def built(scene, structure, **options):
    """The structure ``structure`` over ``scene`` with ``options``, built once per test session (tests
    only query structures, never change them)."""
    key = (id(scene), structure, tuple(sorted(options.items())))
    if key not in _BUILT:
        _BUILT[key] = (scene, st.build(scene, structure, **options))  # (keeps the scene, so its id stays its own)
    return _BUILT[key][1]


@pytest.fixture(params=list(_SCENES))
def procedural_scene(request):
    return scene_by_name(request.param)


@pytest.fixture(params=STRUCTURES)
def structure(request):
    return request.param


@pytest.fixture(params=DTYPES)
def dtype(request):
    return request.param


def _compile_lock_dir():
    """The folder of the compile locks shared by this run's pytest-xdist workers (None without xdist)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not run or int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) < 2:
        return None
    import tempfile

    return os.path.join(tempfile.gettempdir(), f"spacetrees-compile-locks-{run}")


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled_once():
    """Under pytest-xdist, each kernel specialisation is compiled by one worker only: a worker that
    needs a kernel another is compiling waits for it and loads it from Numba's disk cache
    (:func:`spacetrees._warmup.share_compiles`). Each worker then first compiles the ray kernels of
    every structure, storage dtype and query (:func:`spacetrees._warmup.precompile_jobs`), worker ``k``
    of ``n`` starting at its own ``k/n`` of the list (:func:`spacetrees._warmup.share`) and skipping
    the jobs another worker is on, so the workers compile different kernels at the same time (the
    structures' kernels take minutes each to compile on a slow CPU; without this, both workers
    compiled the same octree and k-d tree kernels side by side). ``SPACETREES_TEST_WARMUP=0`` turns
    the warm-up off (not the sharing)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    lock_dir = _compile_lock_dir()
    if lock_dir is not None and worker.startswith("gw"):
        from spacetrees import _warmup

        _warmup.share_compiles(lock_dir)
        if os.environ.get("SPACETREES_TEST_WARMUP", "1") != "0":
            jobs = [(name, dtype) for name in st.structures() for dtype in DTYPES]
            _warmup.precompile_jobs(_warmup.share(jobs, int(worker[2:]), workers), lock_dir=lock_dir)
    yield


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``--dist loadgroup``), run all tests of one structure in one worker, so that
    each worker compiles the kernels of its own structures once (compilation dominates a cold run)."""
    for item in items:
        callspec = getattr(item, "callspec", None)
        if callspec is not None and "structure" in callspec.params:
            group = str(callspec.params["structure"])
        else:
            group = item.module.__name__
        item.add_marker(pytest.mark.xdist_group(group))
