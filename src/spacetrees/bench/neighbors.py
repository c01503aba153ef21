"""``spacetrees bench --neighbors``: the post-office query (k nearest points) of
:class:`~spacetrees.neighbors.KDTree` and :class:`~spacetrees.neighbors.PointGrid` against scipy's
``cKDTree``, ``pykdtree`` and Open3D's ``KDTreeFlann``, on the same points and queries, in one run.

Every library gets the same number of threads: scipy through ``workers``, spacetrees through Numba's
thread count, pykdtree through ``OMP_NUM_THREADS`` (set before pykdtree is first imported; the row says
when it was imported earlier), Open3D's ``KDTreeFlann`` has no batch query and is called once per query
point from Python (one thread), on a subset of the queries. Times are medians of ``repeats`` runs; the
results of every library are checked against scipy's (distances to 1e-12 relative).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

#: Neighbour counts measured.
KS = (1, 8)
#: Queries given to Open3D's one-query-at-a-time search.
OPEN3D_QUERIES = 20000


def _libraries(threads):
    """``name -> (build(data), query(tree, x, k) -> (d, i), note)`` for the libraries that import."""
    from ..neighbors import KDTree, PointGrid

    libs = {}
    skipped = {}
    try:
        from scipy.spatial import cKDTree

        libs["scipy.cKDTree"] = (lambda d: cKDTree(d, leafsize=16), lambda t, x, k: t.query(x, k=k, workers=threads), "")
    except ImportError as exc:
        skipped["scipy.cKDTree"] = str(exc)
    libs.update({
        "spacetrees.KDTree": (lambda d: KDTree(d, leafsize=16), lambda t, x, k: t.query(x, k=k, workers=threads), ""),
        "spacetrees.PointGrid": (lambda d: PointGrid(d), lambda t, x, k: t.query(x, k=k, workers=threads), ""),
    })
    note = ""
    if "pykdtree.kdtree" not in sys.modules:
        os.environ["OMP_NUM_THREADS"] = str(threads)
    elif os.environ.get("OMP_NUM_THREADS") != str(threads):
        note = f"imported before the bench: OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}"
    try:
        from pykdtree.kdtree import KDTree as PyKDTree

        libs["pykdtree"] = (lambda d: PyKDTree(d, leafsize=16), lambda t, x, k: t.query(x, k=k), note)
    except ImportError as exc:
        skipped["pykdtree"] = str(exc)
    try:
        import open3d as o3d

        def o3d_build(d):
            pcd = o3d.geometry.PointCloud()
            pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(d, np.float64))
            return o3d.geometry.KDTreeFlann(pcd)

        def o3d_query(t, x, k):
            dist = np.empty((len(x), k))
            idx = np.empty((len(x), k), np.int64)
            for q in range(len(x)):
                _, i, d2 = t.search_knn_vector_3d(x[q], k)
                idx[q] = np.asarray(i)
                dist[q] = np.sqrt(np.asarray(d2))
            return (dist[:, 0], idx[:, 0]) if k == 1 else (dist, idx)

        libs["open3d.KDTreeFlann"] = (o3d_build, o3d_query, f"one query per Python call, {OPEN3D_QUERIES} queries")
    except Exception as exc:  # ImportError, OSError (missing system library)
        skipped["open3d.KDTreeFlann"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    return libs, skipped


def run_neighbors(points=1_000_000, queries=1_000_000, dims=(3, 2), distributions=("uniform", "clustered"),
                  ks=KS, threads=2, repeats=3, seed=0, dtype="float64", progress=print):
    """Measure build time and k-NN queries/s of every library on every point set.

    Returns
    -------
    dict
        ``{"config": ..., "skipped": {library: reason}, "rows": [...]}``; a row holds ``library``,
        ``dims``, ``distribution``, ``k``, ``build_s``, ``query_s``, ``queries``, ``queries_per_s``,
        ``agrees`` (with scipy) and ``note``.
    """
    from .._config import set_threads
    from ..neighbors._samples import sample_points

    set_threads(threads)
    libs, skipped = _libraries(threads)
    rows = []
    load = [os.getloadavg()[0]]
    for m in dims:
        for dist in distributions:
            data = sample_points(points, m, dist, seed).astype(dtype)
            x = sample_points(queries, m, "uniform" if dist == "uniform" else dist, seed + 1)
            names = [name for name in libs if m == 3 or not name.startswith("open3d")]
            xs = {name: x[:OPEN3D_QUERIES] if name.startswith("open3d") else x for name in names}
            for name in names:  # compile or load kernels outside the timings
                build, query, _ = libs[name]
                query(build(data[:64]), xs[name][:8], max(ks))
            # the libraries take turns in every repeat, so that a change of the machine's load
            # between them shows in every library's median alike
            times = {(name, k): [] for name in names for k in (None,) + tuple(ks)}
            ref, agrees = {}, {}
            for rep in range(max(1, repeats)):
                for name in names:
                    build, query, _ = libs[name]
                    t = time.perf_counter()
                    tree = build(data)
                    times[name, None].append(time.perf_counter() - t)
                    for k in ks:
                        if name.startswith("open3d") and rep:
                            continue  # one Python call per query: one run is long enough
                        t = time.perf_counter()
                        d = query(tree, xs[name], k)[0]
                        times[name, k].append(time.perf_counter() - t)
                        if rep == 0:  # scipy's answers (its row comes first) are the reference
                            d = np.asarray(d, np.float64)
                            if name == "scipy.cKDTree":
                                ref[k] = d
                            agrees[name, k] = None if k not in ref else bool(np.allclose(
                                d, ref[k][: len(d)], rtol=1e-12, atol=0 if dtype == "float64" else 1e-6))
                        del d
                    del tree
            for name in names:
                for k in ks:
                    build_s = float(np.median(times[name, None]))
                    query_s = float(np.median(times[name, k]))
                    row = dict(library=name, dims=m, distribution=dist, k=k, build_s=build_s, query_s=query_s,
                               queries=len(xs[name]), queries_per_s=len(xs[name]) / query_s,
                               agrees=agrees[name, k], note=libs[name][2])
                    rows.append(row)
                    progress(format_row(row))
    load.append(os.getloadavg()[0])
    return {"config": dict(points=points, queries=queries, dims=list(dims), distributions=list(distributions),
                           ks=list(ks), threads=threads, repeats=repeats, seed=seed, dtype=dtype,
                           load_before_after=load, cpus=os.cpu_count()),
            "skipped": skipped, "rows": rows}


def format_row(row):
    agree = {True: "yes", False: "NO", None: "-"}[row["agrees"]]
    return (f"{row['library']:<20} {row['dims']}-D {row['distribution']:<9} k={row['k']:<2} build {row['build_s']:7.3f} s  "
            f"{row['queries_per_s'] / 1e6:7.3f} Mq/s  agrees {agree:<3} {row['note']}")


def format_report(results):
    """Plain-text table: every row, and KDTree's ratio to pykdtree per point set and k."""
    lines = ["library              set              k   build       queries/s   agrees with scipy"]
    lines += [format_row(r) for r in results["rows"]]
    by = {(r["library"], r["dims"], r["distribution"], r["k"]): r for r in results["rows"]}
    lines.append("")
    for (lib, m, dist, k), r in by.items():
        if lib != "spacetrees.KDTree":
            continue
        for peer in ("pykdtree", "scipy.cKDTree"):
            p = by.get((peer, m, dist, k))
            if p:
                lines.append(f"KDTree / {peer:<13} {m}-D {dist:<9} k={k}: queries/s x{r['queries_per_s'] / p['queries_per_s']:.2f}, "
                             f"build time x{r['build_s'] / p['build_s']:.2f}")
    cfg = results["config"]
    if "load_before_after" in cfg:
        lines.append(f"{cfg['threads']} threads each, {cfg['repeats']} repeats (medians), 1-minute load average "
                     f"{cfg['load_before_after'][0]:.1f} before, {cfg['load_before_after'][1]:.1f} after, "
                     f"{cfg['cpus']} CPUs")
    for name, why in results["skipped"].items():
        lines.append(f"skipped {name}: {why}")
    return "\n".join(lines)


def main_from_args(args):
    """``spacetrees bench --neighbors`` with the bench's ``--threads``, ``--repeats``, ``--seed``,
    ``--quick`` and ``--out``; writes ``neighbors.json`` into ``--out``."""
    quick = args.quick
    n = 100_000 if quick else 1_000_000
    results = run_neighbors(points=n, queries=n, threads=args.threads,
                            repeats=args.repeats if args.repeats is not None else (1 if quick else 3), seed=args.seed,
                            progress=(lambda s: None) if args.no_progress else print)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "neighbors.json"
    path.write_text(json.dumps(results, indent=1))
    print(format_report(results))
    print(f"\nwrote {path}")
    return 0
