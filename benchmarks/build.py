"""Build times against Embree's commit: the BVH (float32 and float64 storage) and the k-d tree.

Usage::

    python benchmarks/build.py [--scenes sphere,stadium] [--repeats 5] [--threads 2] [--kdtree] [--out build.json]

Per scene the contenders run alternately (``bvh`` float32, ``bvh`` float64, Embree's construction and
commit, optionally the ``kdtree``), ``--repeats`` rounds, with ``--threads`` Numba threads for
spacetrees (Embree uses its own TBB pool: all cores); reported are the medians and each median's
ratio to Embree's, with the SAH cost of each tree and the closest-hit work per ray (nodes and
primitive tests) on the same camera rays, and whether the hits agree with brute force (a sample).
Embree's build is measured as :meth:`spacetrees.bench.peers.Embree.build` does: ``EmbreeScene()`` +
``TriangleMesh`` + a one-ray ``run`` (which commits). The CPU and the load average go with the figures:
on a shared machine only ratios measured in one run mean anything.
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

import spacetrees as st
from spacetrees._config import set_threads
from spacetrees._kernels.triangles import valid_triangles
from spacetrees.bench.peers import Embree
from spacetrees.bench.rays import camera_rays
from spacetrees.bench.scenes import parse_scene_spec


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def quality(acc, O, D, brute_sample):
    """SAH cost and closest-hit work per ray; agreement with brute force on a sample of the rays."""
    hits, stats = acc.intersect(O, D, stats=True)
    info = acc.info()
    sample = slice(0, len(brute_sample.t))
    agree = bool(np.array_equal(hits.prim[sample], brute_sample.prim) and np.array_equal(hits.t[sample], brute_sample.t))
    return {"sah_cost": info.get("sah_cost"), "sah_cost_wide": info.get("sah_cost_wide"),
            "nodes_per_ray": float(stats.nodes.mean()), "tests_per_ray": float(stats.tests.mean()),
            "agrees_with_brute": agree}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="sphere,stadium")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--kdtree", action="store_true", help="also time the k-d tree build")
    ap.add_argument("--rays", type=int, default=256, help="camera rays per side for the quality figures")
    ap.add_argument("--brute-rays", type=int, default=2000, help="rays checked against brute force")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    set_threads(a.threads)
    emb = Embree()
    if not emb.available:
        raise SystemExit(f"Embree is not available: {emb.reason}")
    contenders = [("bvh", {"dtype": "float32"}), ("bvh", {"dtype": "float64"})]
    if a.kdtree:
        contenders.append(("kdtree", {}))
    tiny = st.demo_scene("cornell")
    for name, opts in contenders:  # compile (or load from the cache) before timing
        st.build(tiny, name, **opts)
    rows = []
    for spec in a.scenes.split(","):
        name, params = parse_scene_spec(spec)
        scene = st.demo_scene(name, **params)
        tris32 = valid_triangles(scene, np.float32)[0].reshape(-1, 3, 3)
        times = {f"{n} {o.get('dtype', 'float32')}": [] for n, o in contenders}
        times["embree"] = []
        load = [os.getloadavg()[0]]
        accs = {}
        for _ in range(a.repeats):
            for n, o in contenders:
                key = f"{n} {o.get('dtype', 'float32')}"
                accs.pop(key, None)
                acc = st.build(scene, n, **o)
                times[key].append(acc.build_seconds)
                accs[key] = acc
            times["embree"].append(emb.build(tris32))
            emb.scene = emb._mesh = None
            load.append(os.getloadavg()[0])
        O, D = camera_rays(scene, a.rays, a.rays)
        O, D = O.astype(np.float64), D.astype(np.float64)
        brute = {dt: st.build(scene, "brute", dtype=dt).intersect(O[: a.brute_rays], D[: a.brute_rays])
                 for dt in ("float32", "float64")}
        med = {k: float(np.median(v)) for k, v in times.items()}
        row = {"scene": spec, "triangles": int(scene.n_triangles), "threads": a.threads,
               "load_average": [round(x, 2) for x in load], "median_seconds": med, "all_seconds": times,
               "ratio_to_embree": {k: med[k] / med["embree"] for k in med if k != "embree"},
               "quality": {k: quality(acc, O, D, brute[acc.options["dtype"]]) for k, acc in accs.items()}}
        rows.append(row)
        print(f"{spec} ({scene.n_triangles} triangles), load {min(load):.1f}-{max(load):.1f}:")
        for k, v in med.items():
            q = row["quality"].get(k)
            extra = (f"  SAH {q['sah_cost']}  nodes/ray {q['nodes_per_ray']:.1f}  tests/ray {q['tests_per_ray']:.1f}  "
                     f"brute agrees {q['agrees_with_brute']}") if q else ""
            ratio = f"  {row['ratio_to_embree'][k]:.2f}x Embree" if k != "embree" else ""
            print(f"  {k:16s} {v:7.3f} s{ratio}{extra}")
    out = {"cpu": cpu_name(), "cores": os.cpu_count(), "rows": rows}
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
