"""Dynamic scenes: BVH refit against rebuild, and instances against a flattened BVH, same run.

1. **Refit** (the issue's bar): every vertex of the bunny moved by a random offset of ``--offset`` times
   the diagonal (default 1e-3); a fresh BVH build of the moved mesh and ``refit`` of a built tree are
   timed alternately ``--repeats`` times (median), with ``--threads`` Numba threads; the SAH cost ratio
   is reported, and the refitted tree's closest hits are checked against ``brute`` on the moved mesh.
2. **Rebuild rule**: for growing twists and random offsets, the refitted tree's cost ratio against its
   ray time relative to a fresh build (camera and random rays, median of ``--repeats``).
3. **Instances**: the stadium as two objects (the field and the teapot); ``set_transform`` of the
   teapot against a BVH rebuild of the flattened scene, and closest-hit rate of the instances against
   the flattened BVH on camera rays.

Usage::

    python benchmarks/dynamic.py                 # a few minutes on a busy 2-core machine
    python benchmarks/dynamic.py --quick --out dynamic.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees.instances import Instances
from spacetrees.instances._cli import split_teapot, teapot_path

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("SPACETREES_MESHES", ROOT.parent / "shared" / "meshes"))


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def refit_bar(scene, offset, repeats, threads, rays):
    lo, hi = scene.bounds
    rng = np.random.default_rng(0)
    moved = scene.vertices + rng.normal(scale=offset * np.linalg.norm(hi - lo), size=scene.vertices.shape)
    moved_scene = st.Scene(moved, scene.faces)
    st.build(scene, "bvh").refit(moved)  # compile outside the timings
    build_s, refit_s, stats = [], [], None
    for _ in range(repeats):
        t, _ = _timed(lambda: st.build(moved_scene, "bvh"))
        build_s.append(t)
        accel = st.build(scene, "bvh")
        t, stats = _timed(lambda: accel.refit(moved, rebuild=False))
        refit_s.append(t)
    o = rng.uniform(lo, hi, (rays, 3))
    d = rng.normal(size=(rays, 3))
    h = accel.intersect(o, d, threads=threads)
    g = st.build(accel.scene, "brute", dtype="float32").intersect(o, d, threads=threads)
    b, r = statistics.median(build_s), statistics.median(refit_s)
    return {"triangles": scene.n_triangles, "offset": offset, "build_s": b, "refit_s": r, "refit_over_build": r / b,
            "build_all": build_s, "refit_all": refit_s, "cost_ratio": stats.ratio,
            "rays": rays, "prim_mismatches": int(np.sum(h.prim != g.prim)), "t_equal": bool(np.array_equal(h.t, g.t))}


def _twist(v, lo, hi, angle):
    c = (lo + hi) / 2
    th = angle * (v[:, 1] - lo[1]) / (hi[1] - lo[1])
    x, z = v[:, 0] - c[0], v[:, 2] - c[2]
    out = v.copy()
    out[:, 0] = c[0] + x * np.cos(th) - z * np.sin(th)
    out[:, 2] = c[2] + x * np.sin(th) + z * np.cos(th)
    return out


def rule(scene, repeats, threads, quick):
    lo, hi = scene.bounds
    rng = np.random.default_rng(1)
    O, D = st.Camera.default_for(scene, 128 if quick else 256, 128 if quick else 256).rays()
    o2 = rng.uniform(lo, hi, (len(O), 3))
    d2 = rng.normal(size=(len(O), 3))
    cases = [("twist", a, _twist(scene.vertices, lo, hi, a)) for a in (0.5, 1.5, 3.0, 6.0)]
    diag = np.linalg.norm(hi - lo)
    cases += [("offset", a, scene.vertices + rng.normal(scale=a * diag, size=scene.vertices.shape))
              for a in (1e-3, 4e-3, 8e-3)]
    out = []
    for kind, amount, v in cases:
        refitted = st.build(scene, "bvh")
        r = refitted.refit(v, rebuild=False)
        fresh = st.build(refitted.scene, "bvh")
        row = {"motion": kind, "amount": amount, "cost_ratio": r.ratio}
        for name, (oo, dd) in (("camera", (O, D)), ("random", (o2, d2))):
            a, b = [], []
            for _ in range(repeats):
                a.append(_timed(lambda: refitted.intersect(oo, dd, threads=threads))[0])
                b.append(_timed(lambda: fresh.intersect(oo, dd, threads=threads))[0])
            row[f"{name}_time_ratio"] = statistics.median(a) / statistics.median(b)
        out.append(row)
    return out


def instances(triangles, repeats, threads, quick):
    field, teapot = split_teapot(st.demo_scene("stadium", triangles=triangles))
    poses = teapot_path(repeats + 1)
    inst = Instances([(field, None), (teapot, poses[0])])
    cam = st.Camera((0.0, -95.0, 48.0), (0.0, 0.0, 4.0), fov=42.0, width=256 if quick else 512,
                    height=192 if quick else 384)
    O, D = cam.rays()
    update, rebuild, t_inst, t_flat = [], [], [], []
    flat = st.build(inst.flatten(), "bvh")
    inst.intersect(O[:10], D[:10])
    for k in range(repeats):
        update.append(_timed(lambda: inst.set_transform(1, poses[k + 1]))[0])
        scene = inst.flatten()
        rebuild_s, flat = _timed(lambda: st.build(scene, "bvh"))
        rebuild.append(rebuild_s)
        t_inst.append(_timed(lambda: inst.intersect(O, D, threads=threads))[0])
        t_flat.append(_timed(lambda: flat.intersect(O, D, threads=threads))[0])
    h, g = inst.intersect(O, D, threads=threads), flat.intersect(O, D, threads=threads)
    return {"triangles": int(inst.info()["triangles"]), "rays": len(O),
            "set_transform_s": statistics.median(update), "rebuild_s": statistics.median(rebuild),
            "instances_mrays": len(O) / statistics.median(t_inst) / 1e6,
            "flat_bvh_mrays": len(O) / statistics.median(t_flat) / 1e6,
            "hit_agreement": float(np.mean(h.hit == g.hit))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--offset", type=float, default=1e-3)
    p.add_argument("--only", choices=("refit", "rule", "instances"), default=None)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    st.accel._config.set_threads(args.threads)
    bunny = MESHES / "bunny.obj"
    scene = st.load(bunny) if bunny.exists() and not args.quick else st.demo_scene("stadium", triangles=20_000)
    result = {"machine": platform.processor() or platform.machine(), "threads": args.threads,
              "load": os.getloadavg(), "mesh": str(bunny) if bunny.exists() and not args.quick else "stadium 20k"}
    if args.only in (None, "refit"):
        result["refit"] = r = refit_bar(scene, args.offset, args.repeats, args.threads, 2000 if args.quick else 20000)
        print(f"refit ({r['triangles']} triangles, offset {args.offset:g} x diagonal): build {r['build_s'] * 1e3:.1f} ms, "
              f"refit {r['refit_s'] * 1e3:.1f} ms = {r['refit_over_build']:.3f}x the build; SAH cost x{r['cost_ratio']:.2f}; "
              f"{r['prim_mismatches']} of {r['rays']} rays differ from brute (t identical: {r['t_equal']})")
    if args.only in (None, "rule"):
        result["rule"] = rows = rule(scene, args.repeats, args.threads, args.quick)
        for row in rows:
            print(f"{row['motion']:>6} {row['amount']:<6g}: cost ratio {row['cost_ratio']:5.2f}, ray time refitted/fresh "
                  f"camera {row['camera_time_ratio']:.2f}, random {row['random_time_ratio']:.2f}")
    if args.only in (None, "instances"):
        result["instances"] = r = instances(20_000 if args.quick else 200_000, args.repeats, args.threads, args.quick)
        print(f"instances (stadium {r['triangles']} triangles, teapot moving): set_transform {r['set_transform_s'] * 1e3:.3f} ms, "
              f"BVH rebuild {r['rebuild_s'] * 1e3:.0f} ms; camera rays {r['instances_mrays']:.2f} Mrays/s against "
              f"{r['flat_bvh_mrays']:.2f} for the flattened BVH ({r['hit_agreement']:.2%} same hit/miss)")
    result["load_after"] = os.getloadavg()
    print(f"threads {args.threads}; load average {result['load'][0]:.1f} before, {result['load_after'][0]:.1f} after")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
