"""The compile-time machinery: compile locks shared between processes, warm-up job claims and the
rewrites of Numba's inlining and copy propagation (same results, less copying)."""

from __future__ import annotations

import multiprocessing
import os

import numba
import numpy as np
import pytest

from spacetrees import _config, _warmup


def _hold(lock_dir, key, ready, release):
    with _warmup._file_lock(lock_dir, key) as mine:
        assert mine
        ready.set()
        release.wait(30)


@pytest.fixture
def held(tmp_path):
    """A lock ``job bvh float64 count`` held by another process while the test runs."""
    ctx = multiprocessing.get_context("spawn")
    ready, release = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=_hold, args=(str(tmp_path), "job bvh float64 count", ready, release))
    proc.start()
    assert ready.wait(60)
    yield str(tmp_path)
    release.set()
    proc.join(30)


@pytest.mark.skipif(os.name != "posix", reason="file locks are POSIX here")
def test_file_lock_is_exclusive_between_processes(held):
    with _warmup._file_lock(held, "job bvh float64 count", block=False) as mine:
        assert not mine
    with _warmup._file_lock(held, "job bvh float64 intersect", block=False) as mine:
        assert mine
    with _warmup._file_lock(held, "job bvh float64 intersect", block=False) as mine:
        assert mine  # released at the end of the block


@pytest.mark.skipif(os.name != "posix", reason="file locks are POSIX here")
def test_warm_up_skips_the_jobs_another_process_holds(held, monkeypatch):
    done = []
    monkeypatch.setattr(_warmup, "precompile_query", lambda name, dtype, query: done.append((name, dtype, query)))
    ran = _warmup.precompile_jobs([("bvh", "float64"), ("grid", "float32")], lock_dir=held)
    assert ran == 2 * len(_warmup.QUERIES) - 1
    assert ("bvh", "float64", "count") not in done and ("grid", "float32", "count") in done
    assert _warmup.precompile_jobs([("bvh", "float64")]) == len(_warmup.QUERIES)  # no lock folder: all


def test_share_is_a_rotation():
    jobs = list(range(10))
    assert _warmup.share(jobs, 0, 2) == jobs
    assert _warmup.share(jobs, 1, 2) == jobs[5:] + jobs[:5]
    assert _warmup.share(jobs, 0, 1) == jobs


def test_precompile_query_rejects_an_unknown_query():
    with pytest.raises(ValueError, match="query must be one of"):
        _warmup.precompile_query("brute", "float64", "nearest")


@numba.njit(inline="always")
def _branchy(x, k):
    # several blocks and locals: what the inlining rewrite copies
    s = 0.0
    for i in range(k):
        if x[i] > 0.5:
            s += x[i]
        elif x[i] < 0.1:
            s -= 1.0
        else:
            t = x[i] * 2.0
            s += t * t
    return s


@numba.njit(parallel=True)
def _uses_branchy(x):
    out = np.empty(4)
    for j in numba.prange(4):
        out[j] = _branchy(x, j + 1) + _branchy(x[::-1], j + 2)
    return out


def test_numba_rewrites_keep_results():
    """With this project's Numba (0.68) both rewrites apply; an inlined multi-block function in a
    parallel kernel (inlining + copy propagation) computes what the plain Python does."""
    x = np.random.default_rng(3).random(8)
    want = [_branchy.py_func(x, j + 1) + _branchy.py_func(x[::-1], j + 2) for j in range(4)]
    np.testing.assert_allclose(_uses_branchy(x), want, rtol=0, atol=0)
    from numba.core import inline_closurecall, ir_utils  # (rewritten at the first compile of the process)
    from numba.parfors import array_analysis

    if os.environ.get("SPACETREES_FAST_COMPILE", "1") != "0" and numba.__version__.startswith("0.68"):
        assert getattr(inline_closurecall.InlineWorker.inline_ir, "_spacetrees_patched", False)
        assert getattr(ir_utils.copy_propagate, "_spacetrees_patched", False)
        assert getattr(array_analysis.ShapeEquivSet.clone, "_spacetrees_patched", False)


def _plain():
    return 1


def test_rewrite_applies_only_to_the_expected_source():
    import sys

    here = sys.modules[__name__]
    assert _config._rewrite(here, "_plain", ("return 7", "return 2", 1)) is False
    assert _config._rewrite(here, "_plain", ("return 1", "return 2", 1), ("absent", "x", 1)) is False
    assert _plain() == 1
    assert _config._rewrite(here, "_plain", ("return 1", "return 2", 1)) is True
    assert here._plain() == 2 and here._plain._spacetrees_patched


def test_busy_jobs_are_put_off_and_tried_again(tmp_path, monkeypatch):
    calls = []

    def fake(name, dtype, query):
        calls.append((name, query))
        if query in ("count", "blocks") and calls.count((name, query)) == 1:
            raise _warmup.Busy("kernel being compiled elsewhere")
        if query == "intersect_all" and calls.count((name, query)) < 4:
            raise _warmup.Busy("still busy")

    monkeypatch.setattr(_warmup, "precompile_query", fake)
    monkeypatch.setattr(_warmup.time, "sleep", lambda s: None)
    ran = _warmup.precompile_jobs([("bvh", "float64")], lock_dir=str(tmp_path))
    assert ran == len(_warmup.QUERIES)
    assert calls[-5:] == [("bvh", "blocks"), ("bvh", "count"), ("bvh", "intersect_all"), ("bvh", "intersect_all"),
                          ("bvh", "intersect_all")]
    assert not getattr(_warmup._state, "skip_busy", False)
