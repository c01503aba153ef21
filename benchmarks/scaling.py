"""The O(log n) claim (slide 8): build time, memory and ns per ray of every structure against scene size.

The same study as ``spacetrees bench --scaling`` (:mod:`spacetrees.bench.scaling`), with the same
options: scenes of one family at growing tessellation (``--families torus,stadium``; ``--sizes``, default
1k to 10M triangles), 256x256 camera rays and 65,536 random rays (the same rays at every size), closest
hit with 1 thread and with ``--threads``, medians of ``--repeats``; fitted build exponents (``n^a``
against ``n log n``) and per-ray models (``a*log(n)+b``, ``c*n^(1/3)+d``, ``k*n^e``). Writes
``OUT/scaling.json`` and ``OUT/scaling.png`` and prints the tables.

Usage::

    python benchmarks/scaling.py --out scaling-results                     # torus, 1k to 10M
    python benchmarks/scaling.py --families stadium --sizes 1e3,1e4,1e5,1e6 --out stadium-results
    python benchmarks/scaling.py --quick --out quick                        # up to 100k, a few minutes
    python benchmarks/scaling.py --from-json a/scaling.json,b/scaling.json --out both   # merge, re-plot, tables
"""

from __future__ import annotations

import argparse
import json
import sys

from spacetrees.bench.command import add_arguments
from spacetrees.bench.scaling import fits, format_markdown, format_scaling, main_from_args, write_scaling


def from_json(paths, out):
    """Merge the families of saved studies (partial ones too), refit, re-plot and print the tables."""
    merged = None
    for path in paths:
        res = json.loads(open(path).read())
        if merged is None:
            merged = res
            continue
        for family, fam in res["families"].items():
            have = merged["families"].setdefault(family, {"sizes": {}, "rows": [], "stopped": {}, "load": []})
            have["sizes"].update(fam["sizes"])
            have["rows"] += fam["rows"]
            have["load"] += fam.get("load", [])
            have["stopped"].update(fam["stopped"])  # the later run's word on a structure wins
        merged["seconds"] = merged.get("seconds", 0) + res.get("seconds", 0)
        merged["load"]["end"] = res["load"].get("end", res["load"]["start"])
    for fam in merged["families"].values():
        fam["sizes"] = dict(sorted(fam["sizes"].items(), key=lambda kv: kv[1]))
        fam["rows"].sort(key=lambda r: r["triangles"])
        for name in dict.fromkeys(r["structure"] for r in fam["rows"]):
            if name not in fam["stopped"]:
                last = max(r["triangles"] for r in fam["rows"] if r["structure"] == name)
                fam["stopped"][name] = f"measured up to {last:,} triangles (the next size was not run)"
        fam["fits"] = fits(fam["rows"], merged["config"]["thread_counts"])
    merged.setdefault("seconds", float("nan"))
    merged["load"].setdefault("end", merged["load"]["start"])
    paths = write_scaling(merged, out)
    print(format_scaling(merged))
    print()
    print(format_markdown(merged))
    print("\nwrote " + ", ".join(map(str, paths)))
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="benchmarks/scaling.py", description=__doc__.splitlines()[0])
    add_arguments(parser)
    parser.add_argument("--from-json", default=None,
                        help="comma-separated scaling.json files: merge their families, re-plot, print the tables")
    parser.set_defaults(out="scaling-results")
    args = parser.parse_args(argv)
    if args.from_json:
        return from_json(args.from_json.split(","), args.out)
    args.scaling = True
    return main_from_args(args)


if __name__ == "__main__":
    sys.exit(main())
