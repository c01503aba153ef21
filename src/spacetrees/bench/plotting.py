"""The bench's plot: Mrays/s per scene and structure, peers included, one panel per ray set."""

from __future__ import annotations

import numpy as np

from .rays import RAY_SETS


def plot(results, path):
    """Bar chart of Mrays/s per scene and structure (peers hatched), one panel per ray set (Agg backend).

    Parameters
    ----------
    results : dict
        Of :func:`~spacetrees.bench.run`.
    path : str or Path
        The image file written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = [s["scene"] for s in results["scenes"]]
    structs, peers = [], set()
    for r in results["rows"]:
        if r["structure"] not in structs:
            structs.append(r["structure"])
        if r["kind"] == "peer":
            peers.add(r["structure"])
    by = {(r["scene"], r["structure"]): r for r in results["rows"]}
    sets = [s for s in RAY_SETS if any(s in r["rays"] for r in results["rows"])]
    fig, axes = plt.subplots(len(sets), 1, figsize=(max(8, 1.2 * len(scenes) * max(1, len(structs)) / 3), 3.2 * len(sets)),
                             squeeze=False)
    width = 0.8 / max(1, len(structs))
    x = np.arange(len(scenes))
    for ax, s in zip(axes[:, 0], sets):
        for k, name in enumerate(structs):
            vals = []
            for sc in scenes:
                r = by.get((sc, name))
                v = r["rays"].get(s, {}).get("mrays_per_s") if r and r["status"] == "ok" else None
                vals.append(v if v else np.nan)
            ax.bar(x + (k - (len(structs) - 1) / 2) * width, vals, width, label=name,
                   hatch="//" if name in peers else None)
        ax.set_yscale("log")
        ax.set_ylabel("Mrays/s")
        q = "any hit (shadow rays)" if s == "shadow" else "closest hit"
        ax.set_title(f"{s} rays, {q}, {results['config']['threads']} threads")
        ax.set_xticks(x)
        ax.set_xticklabels(scenes, rotation=20, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=min(len(structs), 8))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
