"""BSP benchmark: split heuristics on real meshes, painter timings, span filling, frustum and portals.

Usage::

    python benchmarks/bsp.py [--quick] [--out results.json] [--meshes DIR]

* heuristics: fragments out, splits (fragments created), depth, balance and build time of
  ``fewest_splits``, ``fewest_splits_plain`` (the same without the lookahead in small subsets,
  ``lookahead=0``), ``balanced``, ``mix`` and ``random`` on the teapot, the bunny and the kitchen
  (``--quick``: the teapot only), each on two polygon inputs: the triangles
  (``merge_coplanar=False``) and the merged coplanar convex polygons (``merge_coplanar=True``);
  then, per mesh and input, the ratio of fragments out ``random / fewest_splits`` (the 2x bar on
  the kitchen compares both heuristics on the same input), printed at the end as a Markdown table;
* painter: a 512x512 view of the bunny, build once, median time per frame over the frames after the
  first (orbiting camera), back to front (painter) and front to back (span filling), with polygons
  visited / drawn / skipped;
* frustum: nodes visited against the total for a close-up view;
* portals: the building scene from inside, cells and polygons drawn against the total.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees.bsp import BSPTree
from spacetrees.painter import camera_path, paint

ROOT = Path(__file__).resolve().parents[1]
#: benchmark rows that are option variants of a heuristic
VARIANTS = {"fewest_splits_plain": {"heuristic": "fewest_splits", "lookahead": 0}}


def heuristics(meshes, names, kinds):
    rows = []
    for name in names:
        scene = st.load(meshes / name)
        for merge in (False, True):
            for h in kinds:
                opts = dict(VARIANTS.get(h, {"heuristic": h}))
                t0 = time.perf_counter()
                tree = BSPTree(scene, merge_coplanar=merge, **opts)
                dt = time.perf_counter() - t0
                i = tree.info()
                row = dict(mesh=name, input="merged" if merge else "triangles", heuristic=h,
                           triangles=i["triangles_in"], polygons_in=i["polygons_in"],
                           merged_polygons=i["merged_polygons"], fragments=i["fragments"], splits=i["splits"],
                           dropped=i["dropped"], depth=i["depth"], balance=round(i["balance"], 3), nodes=i["nodes"],
                           build_seconds=round(dt, 3))
                print(json.dumps(row), flush=True)
                rows.append(row)
    return rows


def ratios(rows):
    """Fragments out of ``random`` over those of ``fewest_splits``, per mesh and polygon input."""
    out = []
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        for inp in ("triangles", "merged"):
            by = {r["heuristic"]: r for r in rows if r["mesh"] == mesh and r["input"] == inp}
            if "random" in by and "fewest_splits" in by:
                fr, ff = by["random"], by["fewest_splits"]
                out.append(dict(mesh=mesh, input=inp, fragments_random=fr["fragments"],
                                fragments_fewest_splits=ff["fragments"],
                                fragments_ratio=round(fr["fragments"] / max(1, ff["fragments"]), 3),
                                splits_ratio=round(fr["splits"] / max(1, ff["splits"]), 3)))
                print(json.dumps({"ratio": out[-1]}), flush=True)
    return out


def table(rows, ratio_rows):
    """The heuristics as a Markdown table, and the kitchen's 2x bar (fewest_splits against random)."""
    lines = ["| mesh | input | polygons in | heuristic | fragments | splits | depth | balance | build s |",
             "|---|---|---:|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['input']} | {r['polygons_in']:,} | {r['heuristic']} | {r['fragments']:,} "
                     f"| {r['splits']:,} | {r['depth']} | {r['balance']:.3f} | {r['build_seconds']:.1f} |")
    lines += ["", "| mesh | input | fragments random | fragments fewest_splits | random / fewest_splits |",
              "|---|---|---:|---:|---:|"]
    for r in ratio_rows:
        lines.append(f"| {r['mesh']} | {r['input']} | {r['fragments_random']:,} | {r['fragments_fewest_splits']:,} "
                     f"| {r['fragments_ratio']:.2f}x |")
    print("\n".join(lines), flush=True)
    for r in ratio_rows:
        if r["mesh"].startswith("kitchen"):
            verdict = "met" if r["fragments_ratio"] >= 2.0 else "NOT met"
            print(f"kitchen ({r['input']}): random / fewest_splits = {r['fragments_ratio']:.2f}x (2x bar {verdict})",
                  flush=True)
    return lines


def orbit(scene, n, size):
    base = st.Camera.default_for(scene, *size)
    rel = base.eye - base.target
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / max(n, 1) * 0.25
        c, s = np.cos(a), np.sin(a)
        eye = base.target + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
        cams.append(st.Camera(eye, base.target, base.up, base.fov, *size))
    return cams


def painter(scene, label, frames, size, heuristic="fewest_splits", merge=True):
    t0 = time.perf_counter()
    tree = BSPTree(scene, heuristic=heuristic, merge_coplanar=merge)
    build = time.perf_counter() - t0
    out = dict(scene=label, heuristic=heuristic, input="merged" if merge else "triangles",
               size=f"{size[0]}x{size[1]}", build_seconds=round(build, 3),
               fragments=tree.n_fragments, nodes=len(tree.layout.planes))
    cams = orbit(scene, frames, size)
    for order in ("back_to_front", "front_to_back"):
        times, stats = [], []
        for cam in cams:
            t = time.perf_counter()
            p = paint(tree, cam, order=order, full=True)
            times.append(time.perf_counter() - t)
            stats.append(p.stats)
        later = times[1:] if len(times) > 1 else times
        s = stats[-1]
        out[order] = dict(
            first_frame_seconds=round(times[0], 4), median_frame_seconds=round(float(np.median(later)), 4),
            polygons_total=s["polygons_total"], polygons_visited=int(np.mean([x["polygons_visited"] for x in stats])),
            drawn=int(np.mean([x["drawn"] for x in stats])), backface_culled=int(np.mean([x["backface_culled"] for x in stats])),
            skipped=int(np.mean([x["skipped"] for x in stats])), nodes_visited=int(np.mean([x["nodes_visited"] for x in stats])),
            nodes_occluded=int(np.mean([x["nodes_occluded"] for x in stats])))
    print(json.dumps(out), flush=True)
    return out, tree


def frustum(tree, size):
    scene = tree.scene
    base = st.Camera.default_for(scene, *size)
    # a close-up: half the distance, looking at a point off the centre
    eye = base.target + 0.45 * (base.eye - base.target)
    lo, hi = scene.bounds
    cam = st.Camera(eye, base.target + 0.25 * (hi - lo) * np.array([1, 0, 0.5]), base.up, 40.0, *size)
    full = paint(tree, cam, full=True)
    t = time.perf_counter()
    fr = paint(tree, cam, frustum=True, full=True)
    dt = time.perf_counter() - t
    same = bool(np.array_equal(full.ids, fr.ids))
    out = dict(nodes_total=fr.stats["nodes_total"], nodes_visited=fr.stats["nodes_visited"],
               nodes_culled=fr.stats["nodes_culled"], polygons_outside=fr.stats["outside_volume"],
               full_seconds=round(full.stats["seconds"], 4), frustum_seconds=round(dt, 4), same_image=same)
    print(json.dumps({"frustum": out}), flush=True)
    return out


def portals(size, frames):
    scene = st.demo_scene("building", rooms_x=5, rooms_y=4)
    t0 = time.perf_counter()
    tree = BSPTree(scene, heuristic="fewest_splits")
    build = time.perf_counter() - t0
    rows = []
    for cam in camera_path(scene, frames, size):
        full = paint(tree, cam, full=True)
        pt = paint(tree, cam, portals=True, full=True)
        both = paint(tree, cam, order="front_to_back", portals=True, full=True)
        rows.append(dict(same=bool(np.array_equal(full.ids, pt.ids) and np.array_equal(full.ids, both.ids)),
                         cells=pt.stats["cells_visible"], drawn_full=full.stats["drawn"], drawn=pt.stats["drawn"],
                         nodes=pt.stats["nodes_visited"], t_full=full.stats["seconds"], t_portal=pt.stats["seconds"],
                         drawn_spans=both.stats["drawn"]))
    rows = rows[1:] if len(rows) > 1 else rows
    out = dict(triangles=scene.n_triangles, fragments=tree.n_fragments, build_seconds=round(build, 3),
               cells_total=len(scene.cells.boxes), nodes_total=len(tree.layout.planes),
               mean_cells_visible=float(np.mean([r["cells"] for r in rows])),
               mean_polygons_drawn_full=float(np.mean([r["drawn_full"] for r in rows])),
               mean_polygons_drawn_portals=float(np.mean([r["drawn"] for r in rows])),
               mean_polygons_drawn_portals_spans=float(np.mean([r["drawn_spans"] for r in rows])),
               mean_nodes_visited_portals=float(np.mean([r["nodes"] for r in rows])),
               median_frame_full=round(float(np.median([r["t_full"] for r in rows])), 4),
               median_frame_portals=round(float(np.median([r["t_portal"] for r in rows])), 4),
               all_same_image=all(r["same"] for r in rows))
    print(json.dumps({"portals": out}), flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="teapot only, fewer frames")
    ap.add_argument("--out", default=None, help="write the results as JSON")
    ap.add_argument("--meshes", default=str(ROOT.parent / "shared" / "meshes"))
    ap.add_argument("--only", choices=["heuristics", "painter"], default=None, help="run one part only")
    args = ap.parse_args(argv)
    meshes = Path(args.meshes)
    names = ["teapot.obj"] if args.quick else ["teapot.obj", "bunny.obj", "kitchen.ply"]
    results = {}
    if args.only in (None, "heuristics"):
        results["heuristics"] = heuristics(meshes, names, ["fewest_splits", "fewest_splits_plain", "balanced", "mix",
                                                                 "random"])
        results["ratios"] = ratios(results["heuristics"])
        results["table"] = table(results["heuristics"], results["ratios"])
    if args.only == "heuristics":
        return _write(results, args.out)
    size = (512, 512)
    frames = 4 if args.quick else 12
    scene = st.load(meshes / ("teapot.obj" if args.quick else "bunny.obj"))
    label = "teapot" if args.quick else "bunny"
    results["painter_triangles"], _ = painter(scene, label, frames, size, merge=False)
    results["painter"], tree = painter(scene, label, frames, size)
    if args.only == "painter":
        return _write(results, args.out)
    results["frustum"] = frustum(tree, size)
    results["portals"] = portals((320, 240), 6 if args.quick else 16)
    return _write(results, args.out)


def _write(results, out):
    if out:
        Path(out).write_text(json.dumps(results, indent=2))
        print(f"wrote {out}")
    return results


if __name__ == "__main__":
    main()
