"""The cost model ``time/ray = B * nodes + I * tests``: its fit over the measured rows, and its estimate per row."""

from __future__ import annotations

import numpy as np


def fit_cost_model(samples):
    """Fit ``seconds_per_ray ~ B * nodes + I * tests`` by relative least squares, with ``B, I >= 0``.

    Parameters
    ----------
    samples : sequence of (nodes, tests, seconds_per_ray)

    Returns
    -------
    dict or None
        ``B_ns, I_ns`` (nanoseconds per node visit / primitive test), the rows used, and the median and
        largest relative error of the model over those rows; None with fewer than 2 usable rows.
    """
    s = np.array([x for x in samples if x[2] and x[2] > 0 and (x[0] > 0 or x[1] > 0)], dtype=np.float64)
    if len(s) < 2:
        return None
    X, y = s[:, :2], s[:, 2]
    A = X / y[:, None]  # relative residuals: (X b - y) / y
    best = None
    candidates = []
    coef, *_ = np.linalg.lstsq(A, np.ones(len(y)), rcond=None)
    if np.all(coef >= 0):
        candidates.append(coef)
    for j in range(2):  # one coefficient forced to zero
        a = A[:, j]
        if np.dot(a, a) > 0:
            c = np.zeros(2)
            c[j] = max(np.dot(a, np.ones(len(y))) / np.dot(a, a), 0.0)
            candidates.append(c)
    for c in candidates:
        err = float(np.sum((A @ c - 1.0) ** 2))
        if best is None or err < best[0]:
            best = (err, c)
    c = best[1]
    rel = np.abs(X @ c - y) / y
    return {"B_ns": float(c[0] * 1e9), "I_ns": float(c[1] * 1e9), "rows": int(len(y)),
            "median_rel_err": float(np.median(rel)), "max_rel_err": float(rel.max()),
            "fit": "relative least squares, B, I >= 0, over closest-hit rows of the spacetrees structures"}


def apply_cost_model(rows):
    """Fit the model over the closest-hit entries of the spacetrees rows and add to every entry
    ``measured_ns_per_ray`` (kernel) and ``model_ns_per_ray``.

    Returns
    -------
    dict or None
        The fit (:func:`fit_cost_model`, with what ``time`` means), None when too few rows.
    """
    samples = []
    for r in rows:
        if r["kind"] != "spacetrees":
            continue
        for e in r["rays"].values():
            if e.get("query") == "closest" and e.get("kernel_seconds") and e.get("nodes_per_ray") is not None:
                samples.append((e["nodes_per_ray"], e["tests_per_ray"], e["kernel_seconds"] / e.get("timed_rays", e["n"])))
    model = fit_cost_model(samples)
    for r in rows:
        for e in r["rays"].values():
            if e.get("kernel_seconds") and e.get("n"):
                e["measured_ns_per_ray"] = e["kernel_seconds"] / e.get("timed_rays", e["n"]) * 1e9
            if model and e.get("nodes_per_ray") is not None:
                e["model_ns_per_ray"] = e["nodes_per_ray"] * model["B_ns"] + e["tests_per_ray"] * model["I_ns"]
    if model:
        model["time"] = "kernel seconds per ray (wall, all threads), closest hit"
    return model
