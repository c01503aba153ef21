"""The bars of the project's issues, evaluated on the measured rows (temporarily inside the library)."""

from __future__ import annotations

# The issues' bars that this benchmark measures: (id, description, numerator, denominator, scenes, ray sets,
# threshold on numerator/denominator rays/s or None when the ratio is only reported).
_THROUGHPUT_BARS = (
    ("bvh-vs-embree", "BVH closest hit >= 0.75x Embree", "bvh", "embree", ("sphere", "stadium"),
     ("coherent", "incoherent"), 0.75),
    ("grid-vs-bvh", "uniform grid within 1.5x of the BVH", "grid", "bvh", ("uniform",),
     ("coherent", "incoherent"), 1 / 1.5),
    ("nested-vs-grid", "nested grid >= 5x the uniform grid", "nested_grid", "grid", ("stadium",),
     ("coherent", "incoherent"), 5.0),
    ("kdtree-vs-bvh", "k-d tree within 1.3x of the BVH", "kdtree", "bvh", ("sphere", "meshes"),
     ("coherent", "incoherent"), 1 / 1.3),
    ("octree-vs-grid", "octree vs uniform grid (reported)", "octree", "grid", ("stadium",),
     ("coherent", "incoherent"), None),
)


def bars(rows, scene_rows):
    """Evaluate the issues' performance bars on the measured rows (``n/a`` where a side is missing)."""
    family = {s["scene"]: s["family"] for s in scene_rows}
    by = {(r["scene"], r["structure"]): r for r in rows}
    out = []
    for bar_id, text, num, den, scenes, sets, threshold in _THROUGHPUT_BARS:
        for label in [s["scene"] for s in scene_rows]:
            fam = family[label]
            base = label.split(":")[0]
            if fam not in scenes and base not in scenes:
                continue
            for set_name in sets:
                a, b = by.get((label, num)), by.get((label, den))
                item = {"bar": bar_id, "text": text, "scene": label, "rays": set_name, "threshold": threshold}
                ea = a["rays"].get(set_name, {}) if a and a["status"] == "ok" else {}
                eb = b["rays"].get(set_name, {}) if b and b["status"] == "ok" else {}
                if ea.get("mrays_per_s") and eb.get("mrays_per_s"):
                    item["ratio"] = ea["mrays_per_s"] / eb["mrays_per_s"]
                    item["met"] = None if threshold is None else bool(item["ratio"] >= threshold)
                    if ea.get("kernel_mrays_per_s") and num != "embree" and den == "embree":
                        item["kernel_ratio"] = ea["kernel_mrays_per_s"] / eb["mrays_per_s"]
                else:
                    missing = [n for n, r, e in ((num, a, ea), (den, b, eb)) if not e.get("mrays_per_s")]
                    item["ratio"], item["met"] = None, None
                    item["missing"] = ", ".join(
                        f"{n}: {by[(label, n)]['status'] if (label, n) in by else 'not measured'}" for n in missing)
                out.append(item)
    for label in [s["scene"] for s in scene_rows]:
        if family[label] not in ("sphere", "stadium") and label.split(":")[0] not in ("sphere", "stadium"):
            continue
        a, b = by.get((label, "bvh")), by.get((label, "embree"))
        item = {"bar": "bvh-build", "text": "BVH build time <= 2x Embree's (its commit)", "scene": label,
                "rays": None, "threshold": 2.0}
        if a and b and a.get("build_seconds") and b.get("build_seconds"):
            item["ratio"] = a["build_seconds"] / b["build_seconds"]
            item["met"] = bool(item["ratio"] <= 2.0)
            item["sah_cost"] = a["info"].get("sah_cost")
        else:
            item["ratio"], item["met"] = None, None
        out.append(item)
    return out
