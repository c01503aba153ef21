"""The lecture's trade-off of bounding volumes: fit against test cost (sphere, AABB, OBB).

    python benchmarks/volumes.py [--meshes bunny.obj,dragon.obj,teapot.obj] [--rays 200000] [--repeats 5]

For each mesh and volume type: build time, the fit measure (object volume / bounding-volume volume,
mean over the sampled nodes of every level, see ``BVH.fit``), and closest-hit Mrays/s on random rays
and on camera rays, the three volume types alternated in each of ``--repeats`` rounds (median taken),
with the thread count stated. Writes ``volumes.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees import _config

VOLUMES = ("sphere", "aabb", "obb")


def _meshes_dir():
    for p in (Path(__file__).resolve().parents[1].parent / "shared" / "meshes", Path("/work/shared/meshes")):
        if p.exists():
            return p
    return Path(os.environ.get("SPACETREES_MESHES", "."))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="bunny.obj,dragon.obj,teapot.obj")
    ap.add_argument("--rays", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="bench-results")
    args = ap.parse_args(argv)
    _config.set_threads(args.threads)
    rows = []
    for name in args.meshes.split(","):
        scene = st.load(_meshes_dir() / name)
        trees, builds = {}, {}
        for vol in VOLUMES:
            t0 = time.perf_counter()
            trees[vol] = st.build(scene, "bvh", volume=vol)
            builds[vol] = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        lo, hi = scene.bounds
        ext = hi - lo
        o = rng.uniform(lo - 0.2 * ext, hi + 0.2 * ext, (args.rays, 3))
        d = rng.normal(size=(args.rays, 3))
        side = int(np.sqrt(args.rays))
        co, cd = st.Camera.default_for(scene, side, side).rays()
        co, cd = np.broadcast_to(co, cd.shape).reshape(-1, 3), cd.reshape(-1, 3)
        ref = trees["aabb"].intersect(o, d)
        times = {(v, k): [] for v in VOLUMES for k in ("random", "camera")}
        for vol in VOLUMES:  # compile / warm
            assert np.array_equal(trees[vol].intersect(o, d).prim, ref.prim), (name, vol)
            trees[vol].intersect(co, cd)
        for _ in range(args.repeats):
            for vol in VOLUMES:
                for kind, (oo, dd) in (("random", (o, d)), ("camera", (co, cd))):
                    t0 = time.perf_counter()
                    trees[vol].intersect(oo, dd)
                    times[(vol, kind)].append(time.perf_counter() - t0)
        for vol in VOLUMES:
            f = trees[vol].fit()
            _, stats = trees[vol].intersect(co, cd, stats=True)
            row = {"mesh": name, "triangles": int(scene.n_triangles), "volume": vol, "fit": f["mean"],
                   "fit_by_level": [round(x["mean"], 3) for x in f["levels"]], "build_s": builds[vol],
                   "mrays_random": len(o) / np.median(times[(vol, "random")]) / 1e6,
                   "mrays_camera": len(co) / np.median(times[(vol, "camera")]) / 1e6,
                   "volume_tests_per_camera_ray": float(stats.nodes.mean()),
                   "triangle_tests_per_camera_ray": float(stats.tests.mean())}
            rows.append(row)
            print(f"{name:11s} {vol:6s} fit {row['fit']:.3f} (levels {row['fit_by_level']}) build {row['build_s']:.2f} s"
                  f" | {row['mrays_random']:.2f} Mrays/s random, {row['mrays_camera']:.2f} camera | per camera ray "
                  f"{row['volume_tests_per_camera_ray']:.1f} volume tests, {row['triangle_tests_per_camera_ray']:.1f} "
                  "triangle tests", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "volumes.json").write_text(json.dumps({"threads": args.threads, "load": os.getloadavg(), "rows": rows},
                                                 indent=1))
    print(f"threads {args.threads}, load {os.getloadavg()}")


if __name__ == "__main__":
    main()
