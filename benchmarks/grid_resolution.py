"""Grid resolution, mailboxing and nesting, measured on the same rays as the BVH.

For the uniform grid on ``uniform``, ``stadium`` and ``sphere`` it sweeps the density ``lambda``
(cells = lambda * N, cubic cells) and records closest-hit rays/s, build time, bytes per triangle and
the per-ray counters (cells visited, triangle tests, tests the mailbox avoided). It then measures the
mailbox (sizes 0, 4, 16, 64 at the default density), the nested grid against the uniform grid, and
the BVH on every scene, all on the same rays in the same run (each grid's runs interleaved with the
BVH's), with 2 threads, each timing the median of several repeats. Two ray sets, as in
``spacetrees bench``: ``camera`` (the scene's default view) and ``random`` (origins uniform in the
scene bounds, directions uniform on the sphere; the same number of rays). Results go to
``OUT/grid_resolution.json`` (``scenes[name][ray set]``) and a plot ``OUT/grid_resolution.png``.

Usage::

    python benchmarks/grid_resolution.py --out bench-results [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees.bench import random_rays
from spacetrees.grid import DEFAULT_DENSITY

RAY_SETS = ("camera", "random")
DENSITIES = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0]
QUICK_DENSITIES = [0.25, 1.0, 2.0, 4.0, 16.0]


def scenes(quick):
    if quick:
        return {"uniform": st.demo_scene("uniform", objects=512), "stadium": st.demo_scene("stadium", triangles=20000),
                "sphere": st.demo_scene("sphere", triangles=20000)}
    return {"uniform": st.demo_scene("uniform"), "stadium": st.demo_scene("stadium"), "sphere": st.demo_scene("sphere")}


def _run(accel, o, d, threads):
    t0 = time.perf_counter()
    accel.intersect(o, d, threads=threads)
    return time.perf_counter() - t0


def timed(accel, o, d, args, ref=None):
    """Median closest-hit rays/s over up to ``args.repeats`` runs (fewer once ``args.budget`` s are
    spent). With ``ref`` (the BVH), its runs are interleaved with this structure's, so that both see
    the same load on a shared machine, and ``vs_bvh`` is the ratio of the two medians."""
    accel.intersect(o[:64], d[:64], threads=args.threads)  # compile / warm
    times, ref_times = [], []
    for _ in range(args.repeats):
        times.append(_run(accel, o, d, args.threads))
        if ref is not None:
            ref_times.append(_run(ref, o, d, args.threads))
        if sum(times) > args.budget:
            break
    _, stats = accel.intersect(o, d, threads=args.threads, stats=True)
    s = stats.summary()
    out = {
        "rays_per_s": len(o) / float(np.median(times)), "runs": len(times),
        "cells_per_ray": s["nodes"], "tests_per_ray": s["tests"], "mailbox_skips_per_ray": s["mailbox_skips"],
    }
    if ref is not None:
        out["bvh_rays_per_s"] = len(o) / float(np.median(ref_times))
        out["vs_bvh"] = out["rays_per_s"] / out["bvh_rays_per_s"]
    return out


def measure(scene, structure, o, d, args, ref=None, **options):
    t0 = time.perf_counter()
    accel = st.build(scene, structure, **options)
    build = time.perf_counter() - t0
    out = {"structure": structure, "options": {k: v for k, v in options.items()}, "build_s": build,
           "bytes_per_triangle": accel.nbytes / max(1, scene.n_triangles)}
    info = accel.info()
    for key in ("resolution", "cells", "grids", "depth", "mean_triangles_per_nonempty_cell",
                "empty_cell_fraction", "references_per_triangle"):
        if key in info:
            out[key] = info[key]
    out.update(timed(accel, o, d, args, ref))
    vs = f"  x{out['vs_bvh']:.2f} of bvh" if "vs_bvh" in out else ""
    print(f"  {structure:12s} {json.dumps(options):22s} {out['rays_per_s'] / 1e6:7.3f} Mrays/s{vs}  "
          f"build {build:6.2f}s  {out['bytes_per_triangle']:6.1f} B/tri  cells/ray {out['cells_per_ray']:7.1f}  "
          f"tests/ray {out['tests_per_ray']:8.1f}  skips/ray {out['mailbox_skips_per_ray']:5.2f}", flush=True)
    del accel
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="bench-results", help="output folder")
    p.add_argument("--quick", action="store_true", help="small scenes and few rays (a smoke run)")
    p.add_argument("--size", type=int, default=None, help="camera image side (rays = size**2)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--budget", type=float, default=3.0, help="stop repeating after this many seconds")
    args = p.parse_args(argv)
    size = args.size or (64 if args.quick else 256)
    densities = QUICK_DENSITIES if args.quick else DENSITIES
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {"threads": args.threads, "rays": size * size, "default_density": DEFAULT_DENSITY, "scenes": {}}
    for name, scene in scenes(args.quick).items():
        side = size // 2 if name == "stadium" else size  # the uniform grid is very slow there
        bvh = st.build(scene, "bvh")
        result["scenes"][name] = {"triangles": int(scene.n_triangles)}
        for ray_set in RAY_SETS:
            if ray_set == "camera":
                o, d = st.Camera.default_for(scene, side, side).rays()
            else:
                o, d = (a.astype(np.float64) for a in random_rays(scene, side * side, 0))
            print(f"{name}: {scene.n_triangles:,} triangles, {len(o):,} {ray_set} rays", flush=True)
            r = {"rays": len(o)}
            r["bvh"] = measure(scene, "bvh", o, d, args)
            r["sweep"] = [measure(scene, "grid", o, d, args, bvh, density=lam) for lam in densities]
            r["grid_default"] = measure(scene, "grid", o, d, args, bvh)
            r["mailbox"] = [measure(scene, "grid", o, d, args, bvh, mailbox=mb) for mb in (0, 4, 16, 64)]
            r["nested_grid"] = measure(scene, "nested_grid", o, d, args, bvh)
            r["grid_over_bvh"] = r["grid_default"]["vs_bvh"]
            r["nested_over_grid"] = r["nested_grid"]["vs_bvh"] / r["grid_default"]["vs_bvh"]
            mb0 = r["mailbox"][0]["tests_per_ray"]
            r["mailbox_saving"] = {str(m["options"]["mailbox"]): 1 - m["tests_per_ray"] / max(mb0, 1e-12)
                                   for m in r["mailbox"]}
            print(f"  grid/bvh = {r['grid_over_bvh']:.2f}   nested/grid = {r['nested_over_grid']:.1f}   "
                  f"mailbox saves (16, 64 entries) {100 * r['mailbox_saving']['16']:.1f}%, "
                  f"{100 * r['mailbox_saving']['64']:.1f}% of tests", flush=True)
            result["scenes"][name][ray_set] = r
        del bvh
    (out_dir / "grid_resolution.json").write_text(json.dumps(result, indent=1))
    _plot(result, out_dir / "grid_resolution.png")
    print(f"wrote {out_dir / 'grid_resolution.json'} and {out_dir / 'grid_resolution.png'}")


def _plot(result, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        print("matplotlib not installed: no plot")
        return
    names = list(result["scenes"])
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4))
    for ax, name in zip(np.atleast_1d(axes), names):
        sc = result["scenes"][name]
        for ray_set, style in zip(RAY_SETS, ("-", ":")):
            r = sc[ray_set]
            lam = [s["options"]["density"] for s in r["sweep"]]
            ax.plot(lam, [s["vs_bvh"] for s in r["sweep"]], "o" + style, label=f"grid / bvh ({ray_set})")
            ax.axhline(r["nested_grid"]["vs_bvh"], color="g", ls=style, lw=0.8, label=f"nested_grid / bvh ({ray_set})")
        ax.axhline(1 / 1.5, color="k", lw=0.8, ls="--", label="bar: within 1.5x of the BVH")
        ax.axvline(result["default_density"], color="r", lw=0.8, label="default density")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("density (cells per triangle)")
        ax.set_ylabel("closest-hit rays/s relative to the BVH")
        ax.set_title(f"{name} ({sc['triangles']:,} triangles)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
