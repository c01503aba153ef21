"""BSP set operations and frustum clipping by merging: times against manifold3d, work against the box test.

Usage::

    python benchmarks/bsp_boolean.py [--quick] [--repeat 5] [--out results.json] [--meshes DIR]

* boolean: ``spacetrees.bsp.boolean`` against ``trimesh.boolean`` with the manifold3d engine on the same
  closed meshes (two icospheres, a torus and a box, the armadillo decimated to 2,000 and 5,000
  triangles against a shifted copy of itself; ``--quick``: the generated ones only), the two run
  alternately ``--repeat`` times, medians; volume and area relative differences, watertightness, and
  our time split into the two trees, the classification and the mesh assembly;
* frustum: on the building (default view and views along its camera path) and the stadium,
  ``clip_to_frustum`` (the merge with the frustum's tree) against the painter's box-against-planes
  culling (``paint(..., frustum=True)``): nodes and polygons visited by each, the merge's own work and
  time, frame times (merged tree painted with no tests, against the box-culled paint), and whether the
  images are identical.

Threads: every kernel here is serial (one thread). Print ``uptime``'s load beside the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees.bsp import BSPTree, boolean, clip_to_frustum
from spacetrees.painter import paint

ROOT = Path(__file__).resolve().parents[1]
OPS = ("union", "intersection", "difference")


def _decimated(meshes, name, target):
    import open3d as o3d
    import trimesh

    om = o3d.io.read_triangle_mesh(str(Path(meshes) / name))
    d = om.remove_duplicated_vertices().simplify_quadric_decimation(target)
    return trimesh.Trimesh(np.asarray(d.vertices), np.asarray(d.triangles))


def boolean_inputs(meshes, quick):
    import trimesh

    out = {
        "icospheres (2 x 1,280)": (trimesh.creation.icosphere(3),
                                   trimesh.creation.icosphere(3).apply_translation((0.7, 0.2, 0.1))),
        "torus (1,152) and box": (trimesh.creation.torus(1.0, 0.3, 48, 12),
                                  trimesh.creation.box((1, 1, 1)).apply_translation((0.8, 0, 0))),
    }
    if not quick and (Path(meshes) / "armadillo.obj").exists():
        for target in (2000, 5000):
            m = _decimated(meshes, "armadillo.obj", target)
            if m.is_watertight:
                s = m.scale
                out[f"armadillo {target:,} x 2 (shifted)"] = (m, m.copy().apply_translation((0.3 * s, 0.1 * s, 0.05 * s)))
    return out


def bench_boolean(inputs, repeat):
    import trimesh

    rows = []
    for name, (ma, mb) in inputs.items():
        sa, sb = (st.Scene(np.asarray(m.vertices), np.asarray(m.faces)) for m in (ma, mb))
        for op in OPS:
            ours, ref_t, info = [], [], None
            for _ in range(repeat):
                t0 = time.perf_counter()
                out, info = boolean(sa, sb, op, info=True)
                ours.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                ref = getattr(trimesh.boolean, op)([ma, mb], engine="manifold")
                ref_t.append(time.perf_counter() - t0)
            m = trimesh.Trimesh(out.vertices, out.faces, process=False)
            rv, ra = float(ref.volume), float(ref.area)
            row = dict(input=name, op=op, ours_s=float(np.median(ours)), manifold_s=float(np.median(ref_t)),
                       ratio=float(np.median(ours) / np.median(ref_t)),
                       volume_rel=abs(float(m.volume) - rv) / max(abs(rv), 1e-300),
                       area_rel=abs(float(m.area) - ra) / max(ra, 1e-300), watertight=bool(m.is_watertight),
                       triangles_out=len(out.faces), manifold_triangles=len(ref.faces),
                       trees_s=info["seconds_trees"], classify_s=info["seconds_classify"], mesh_s=info["seconds_mesh"])
            rows.append(row)
            print(f"{name:34s} {op:12s} ours {row['ours_s'] * 1e3:8.1f} ms  manifold {row['manifold_s'] * 1e3:7.1f} ms "
                  f"({row['ratio']:6.1f}x)  vol {row['volume_rel']:.1e} area {row['area_rel']:.1e} "
                  f"watertight {row['watertight']}  [trees {row['trees_s'] * 1e3:.0f} / classify "
                  f"{row['classify_s'] * 1e3:.0f} / mesh {row['mesh_s'] * 1e3:.0f} ms]", flush=True)
    return rows


def _views(scene, size):
    cams = [("default", st.Camera.default_for(scene, *size))]
    path = scene.camera_path
    if path is not None:
        for k in range(0, len(path) - 1, max(1, (len(path) - 1) // 4)):
            cams.append((f"path {k}", st.Camera(path[k], path[k + 1], (0, 0, 1), 70.0, *size)))
    return cams


def bench_frustum(repeat, size):
    rows = []
    for name, kw in (("building", {}), ("stadium", {"triangles": 20000})):
        scene = st.demo_scene(name, **kw)
        tree = BSPTree(scene, dtype="float64")
        for view, cam in _views(scene, size):
            box_t, merge_t, paint_t = [], [], []
            for _ in range(repeat):
                t0 = time.perf_counter()
                box = paint(tree, cam, frustum=True, full=True)
                box_t.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                clipped, s = clip_to_frustum(tree, cam)
                merge_t.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                merged = paint(clipped, cam, full=True)
                paint_t.append(time.perf_counter() - t0)
            row = dict(scene=name, view=view, nodes_total=s["nodes_total"], polygons_total=s["fragments_total"],
                       box_nodes_visited=box.stats["nodes_visited"], box_polygons_visited=box.stats["polygons_visited"],
                       merge_nodes_visited=s["nodes_visited"], merge_polygons_tested=s["fragments_tested"],
                       merged_nodes=s["nodes_kept"], merged_polygons=s["fragments_kept"],
                       polygons_clipped=s["fragments_clipped"], drawn=merged.stats["drawn"],
                       same_image=bool(np.array_equal(box.ids, merged.ids) and np.array_equal(box.image, merged.image)),
                       box_paint_ms=float(np.median(box_t)) * 1e3, merge_ms=float(np.median(merge_t)) * 1e3,
                       merged_paint_ms=float(np.median(paint_t)) * 1e3)
            rows.append(row)
            print(f"{name:8s} {view:8s} nodes: box {row['box_nodes_visited']:5d} | merge {row['merge_nodes_visited']:5d} "
                  f"-> {row['merged_nodes']:5d} / {row['nodes_total']};  polygons: box {row['box_polygons_visited']:5d} | "
                  f"merged {row['merged_polygons']:5d} ({row['polygons_clipped']} clipped) / {row['polygons_total']}; "
                  f"drawn {row['drawn']}; same image {row['same_image']};  box paint {row['box_paint_ms']:.1f} ms, "
                  f"merge {row['merge_ms']:.1f} ms + paint {row['merged_paint_ms']:.1f} ms", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--meshes", default=os.environ.get("SPACETREES_MESHES", str(ROOT.parent / "shared" / "meshes")))
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    size = tuple(int(x) for x in args.size.lower().split("x"))
    print(f"load: {os.getloadavg()[0]:.2f} (1 min); threads: 1 (serial kernels)")
    # warm up (compilation) outside the timings
    boolean_inputs(args.meshes, True)
    import trimesh

    w = st.Scene.from_trimesh(trimesh.creation.box((1, 1, 1)))
    for op in OPS:
        boolean(w, w, op)
    res = {"boolean": bench_boolean(boolean_inputs(args.meshes, args.quick), args.repeat),
           "frustum": bench_frustum(args.repeat, size), "load": os.getloadavg()[0]}
    print(f"load at the end: {os.getloadavg()[0]:.2f}")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
