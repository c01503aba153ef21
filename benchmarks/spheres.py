"""Spheres: the cost of the sphere dispatch in the primitive test on triangle-only scenes, and sphere
scenes against their tessellated counterparts.

1. ``--dispatch`` (the default): one process per (source tree, round), alternating between the tree
   before spheres (``--before``, a ``src`` folder) and this one (``--after``), each with its own Numba
   cache; every process builds the structures on the same triangle mesh (the bunny, or an 81,920-triangle
   icosphere when the mesh is absent) and times the closest-hit and any-hit queries of the same random
   rays (median of ``--inner`` calls after a warm-up). Medians over ``--rounds`` rounds per tree.
2. ``--scene``: ``demo_scene("spheres")`` (analytic) against the same spheres as icospheres, per
   structure: build time and closest-hit Mrays/s on camera rays.

Usage::

    python benchmarks/spheres.py --before /work/main/src --rounds 5 --threads 1
    python benchmarks/spheres.py --scene
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("SPACETREES_MESHES", ROOT.parent / "shared" / "meshes"))
if not MESHES.exists():
    MESHES = Path("/work/shared/meshes")


def _one(structures, n_rays, inner, threads):
    """Runs inside a child process: times of each structure's queries on the same rays (JSON)."""
    import spacetrees as st

    path = MESHES / "bunny.obj"
    scene = st.load(path) if path.exists() else st.demo_scene("sphere", triangles=80_000)
    rng = np.random.default_rng(0)
    lo, hi = scene.bounds
    o = rng.uniform(lo, hi, (n_rays, 3))
    d = rng.normal(size=(n_rays, 3))
    out = {"triangles": scene.n_triangles}
    for name in structures:
        accel = st.build(scene, name)
        row = {}
        for q in ("intersect", "occluded"):
            fn = getattr(accel, q)
            fn(o[:1000], d[:1000], threads=threads)  # warm (compiled, cached)
            times = []
            for _ in range(inner):
                t0 = time.perf_counter()
                fn(o, d, threads=threads)
                times.append(time.perf_counter() - t0)
            row[q] = statistics.median(times)
            row[q + "_min"] = min(times)
        out[name] = row
    print("RESULT " + json.dumps(out))


def dispatch(args):
    trees = {"before": os.path.abspath(args.before), "after": str(ROOT / "src")}
    runs = {k: [] for k in trees}
    for r in range(args.rounds + 1):  # round 0 compiles both (discarded)
        for key in (("before", "after") if r % 2 == 0 else ("after", "before")):
            env = dict(os.environ, PYTHONPATH=trees[key],
                       NUMBA_CACHE_DIR=os.environ.get(f"SPHERES_BENCH_CACHE_{key.upper()}", str(ROOT / f".numba_cache_bench_{key}")))
            cmd = [sys.executable, __file__, "--child", ",".join(args.structures), str(args.rays), str(args.inner),
                   str(args.threads)]
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            line = [x for x in res.stdout.splitlines() if x.startswith("RESULT ")][-1]
            if r:
                runs[key].append(json.loads(line[7:]))
            print(f"round {r} {key}: {line[7:]}", flush=True)
    print(f"\nload: {os.getloadavg()}, threads {args.threads}, {args.rays} rays, {args.rounds} rounds")
    summary = {}
    for name in args.structures:
        for q in ("intersect", "occluded"):
            b = statistics.median(x[name][q] for x in runs["before"])
            a = statistics.median(x[name][q] for x in runs["after"])
            bm = min(x[name][q + "_min"] for x in runs["before"])
            am = min(x[name][q + "_min"] for x in runs["after"])
            paired = statistics.median(x[name][q] / y[name][q] for x, y in zip(runs["after"], runs["before"]))
            summary[f"{name}.{q}"] = {"before_s": b, "after_s": a, "after/before": a / b, "min_before_s": bm,
                                      "min_after_s": am, "min after/before": am / bm, "paired median": paired}
            print(f"{name:12s} {q:10s} median before {b * 1e3:8.1f} ms after {a * 1e3:8.1f} ms ({a / b:.3f}); "
                  f"fastest {bm * 1e3:8.1f} / {am * 1e3:8.1f} ms ({am / bm:.3f}); paired rounds {paired:.3f}")
    if args.out:
        Path(args.out).write_text(json.dumps({"runs": runs, "summary": summary}, indent=1))


def scene(args):
    import trimesh

    import spacetrees as st

    analytic = st.demo_scene("spheres")
    parts_v, parts_f, off = [], [], 0
    for c, r in zip(analytic.spheres[:, :3], analytic.spheres[:, 3]):
        m = trimesh.creation.icosphere(subdivisions=args.subdivisions, radius=r)
        parts_v.append(np.asarray(m.vertices) + c)
        parts_f.append(np.asarray(m.faces) + off)
        off += len(m.vertices)
    mesh = st.Scene(np.concatenate(parts_v), np.concatenate(parts_f))
    cam = st.Camera(**{k: v for k, v in analytic.default_view.items()}, width=320, height=240)
    o, d = cam.rays()
    print(f"load {os.getloadavg()}; spheres {analytic.n_spheres}, icospheres {mesh.n_triangles} triangles")
    for name in args.structures:
        for label, s in (("analytic", analytic), ("icospheres", mesh)):
            accel = st.build(s, name)
            accel.intersect(o[:100], d[:100], threads=args.threads)
            times = []
            for _ in range(args.inner):
                t0 = time.perf_counter()
                h = accel.intersect(o, d, threads=args.threads)
                times.append(time.perf_counter() - t0)
            t = statistics.median(times)
            print(f"{name:12s} {label:10s} build {accel.build_seconds * 1e3:8.1f} ms  {len(o) / t / 1e6:6.2f} Mrays/s"
                  f"  hit {h.hit.mean():.3f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", default="/work/main/src", help="src folder of the tree before spheres")
    p.add_argument("--structures", type=lambda s: s.split(","), default=["bvh", "kdtree", "grid"])
    p.add_argument("--rays", type=int, default=200_000)
    p.add_argument("--inner", type=int, default=5)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--subdivisions", type=int, default=4)
    p.add_argument("--scene", action="store_true", help="analytic spheres against icospheres")
    p.add_argument("--out")
    args = p.parse_args(argv)
    if args.scene:
        scene(args)
    else:
        dispatch(args)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _one(sys.argv[2].split(","), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]))
    else:
        main()
