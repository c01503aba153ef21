"""The project's performance targets (the bars of its issues), checked on the ``bench.json`` that
``spacetrees bench`` wrote.

The library's bench reports measured facts only; what this project asks of them lives here. Each bar
compares two rows of the same scene: a throughput bar the Mrays/s of a structure against another
structure or a peer on the closest-hit ray sets (met when the ratio is at least the threshold, or only
reported), a build bar the build seconds (met when the ratio is at most the threshold). A bar whose
side was not measured (skipped, unavailable peer) is ``n/a`` with the reason.

Usage::

    spacetrees bench --out bench-results
    python benchmarks/targets.py bench-results              # or bench-results/bench.json
    python benchmarks/targets.py bench-results --strict     # exit status 1 when a bar is not met
    python benchmarks/targets.py bench-results --json bars.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: Throughput bars: (id, description, numerator, denominator, scene families or names, ray sets,
#: threshold on numerator/denominator Mrays/s, or None when the ratio is only reported).
THROUGHPUT_BARS = (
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
#: Build bars: (id, description, numerator, denominator, scene families or names, largest ratio of build seconds).
BUILD_BARS = (
    ("bvh-build", "BVH build time <= 2x Embree's (its commit)", "bvh", "embree", ("sphere", "stadium"), 2.0),
)


def _scenes_of(scene_rows, scenes):
    """Labels of the measured scenes whose family (or built-in name) is one of ``scenes``."""
    return [s["scene"] for s in scene_rows if s["family"] in scenes or s["scene"].split(":")[0] in scenes]


def bars(results):
    """Evaluate the bars on a bench's results (``n/a`` where a side is missing).

    Parameters
    ----------
    results : dict
        The contents of ``bench.json``.

    Returns
    -------
    list of dict
        One per bar, scene (and ray set): ``bar``, ``text``, ``scene``, ``rays``, ``threshold``,
        ``ratio`` and ``met`` (None when only reported or not measured), and where they apply
        ``missing`` (why), ``kernel_ratio`` (the kernel alone against a peer) and ``sah_cost``.
    """
    rows, scene_rows = results["rows"], results["scenes"]
    by = {(r["scene"], r["structure"]): r for r in rows}
    out = []
    for bar_id, text, num, den, scenes, sets, threshold in THROUGHPUT_BARS:
        for label in _scenes_of(scene_rows, scenes):
            for set_name in sets:
                a, b = by.get((label, num)), by.get((label, den))
                item = {"bar": bar_id, "text": text, "scene": label, "rays": set_name, "threshold": threshold}
                ea = a["rays"].get(set_name, {}) if a and a["status"] == "ok" else {}
                eb = b["rays"].get(set_name, {}) if b and b["status"] == "ok" else {}
                if ea.get("mrays_per_s") and eb.get("mrays_per_s"):
                    item["ratio"] = ea["mrays_per_s"] / eb["mrays_per_s"]
                    item["met"] = None if threshold is None else bool(item["ratio"] >= threshold)
                    if ea.get("kernel_mrays_per_s") and b["kind"] == "peer":
                        item["kernel_ratio"] = ea["kernel_mrays_per_s"] / eb["mrays_per_s"]
                else:
                    missing = [n for n, e in ((num, ea), (den, eb)) if not e.get("mrays_per_s")]
                    item["ratio"], item["met"] = None, None
                    item["missing"] = ", ".join(
                        f"{n}: {by[(label, n)]['status'] if (label, n) in by else 'not measured'}" for n in missing)
                out.append(item)
    for bar_id, text, num, den, scenes, threshold in BUILD_BARS:
        for label in _scenes_of(scene_rows, scenes):
            a, b = by.get((label, num)), by.get((label, den))
            item = {"bar": bar_id, "text": text, "scene": label, "rays": None, "threshold": threshold}
            if a and b and a.get("build_seconds") and b.get("build_seconds"):
                item["ratio"] = a["build_seconds"] / b["build_seconds"]
                item["met"] = bool(item["ratio"] <= threshold)
                item["sah_cost"] = a["info"].get("sah_cost")
            else:
                item["ratio"], item["met"] = None, None
            out.append(item)
    return out


def format_bars(items):
    """The bars as text, one line each: ``[MET]``, ``[NOT MET]``, ``[reported]`` or ``[n/a]``."""
    out = ["Bars"]
    for b in items:
        state = "n/a" if b["ratio"] is None else ("reported" if b["met"] is None else ("MET" if b["met"] else "NOT MET"))
        extra = f" ({b['missing']})" if b.get("missing") else ""
        if b.get("kernel_ratio") is not None:
            extra += f" (kernel alone {b['kernel_ratio']:.2f})"
        if b.get("sah_cost") is not None:
            extra += f" (SAH cost {b['sah_cost']:.1f})"
        ratio = "-" if b["ratio"] is None else f"{b['ratio']:.2f}"
        out.append(f"  [{state}] {b['text']}: {b['scene']}{' ' + b['rays'] if b['rays'] else ''}: "
                   f"ratio {ratio}{extra}")
    return "\n".join(out)


def load(path):
    """The results in ``path``: a ``bench.json``, or the folder ``spacetrees bench --out`` wrote it to."""
    path = Path(path)
    if path.is_dir():
        path = path / "bench.json"
    with open(path) as fh:
        return json.load(fh)


def main(argv=None):
    parser = argparse.ArgumentParser(description="Check the project's performance bars on a bench.json.")
    parser.add_argument("results", nargs="?", default="bench-results",
                        help="bench.json or the folder holding it (default: bench-results)")
    parser.add_argument("--strict", action="store_true", help="exit status 1 when a bar is not met")
    parser.add_argument("--json", default=None, help="also write the bars to this JSON file")
    args = parser.parse_args(argv)
    items = bars(load(args.results))
    print(format_bars(items))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(items, fh, indent=1)
    return 1 if args.strict and any(b["met"] is False for b in items) else 0


if __name__ == "__main__":
    sys.exit(main())
