"""Dask: Dask arrays in, lazy Dask arrays out, the structure shipped once per worker, renders in tiles,
and a worker killed mid-job. Skipped when dask/distributed are not installed.

One session cluster of two worker processes of one thread each serves every test here (the last one
kills a worker and waits for its nanny to restart it)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import numpy as np
import pytest

da = pytest.importorskip("dask.array")
distributed = pytest.importorskip("distributed")
import cloudpickle  # noqa: E402  (a dependency of distributed)
import dask  # noqa: E402
from PIL import Image  # noqa: E402

import spacetrees as st  # noqa: E402
from spacetrees import _dask  # noqa: E402
from spacetrees.cli import main  # noqa: E402
from spacetrees.neighbors import KDTree  # noqa: E402

pytestmark = pytest.mark.xdist_group("dask")
cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this file

N = 3000


@pytest.fixture(scope="session")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def room():
    scene = st.demo_scene("cornell")
    return scene, st.build(scene, "bvh")


@pytest.fixture(scope="module")
def rays():
    rng = np.random.default_rng(7)
    return rng.uniform(-1.5, 1.5, (N, 3)), rng.normal(size=(N, 3)), rng.uniform(0.5, 3.0, N)


def _same(got, want):
    assert type(got) is type(want)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def test_lazy_without_a_cluster_equals_numpy(room, rays):
    scene, accel = room
    O, D, tmax = rays
    with dask.config.set(scheduler="threads"):
        hits = accel.intersect(da.from_array(O, chunks=(1000, 3)), da.from_array(D, chunks=(700, 3)))
        assert all(isinstance(f, da.Array) for f in hits)
        assert hits.t.chunks == ((1000, 1000, 1000),) and hits.normal.chunks == ((1000, 1000, 1000), (3,))
        _same(st.Hits(*dask.compute(*hits)), accel.intersect(O, D))
        got, stats = accel.intersect(O, da.from_array(D, chunks=500), tmax=tmax, stats=True)
        want, wstats = accel.intersect(O, D, tmax=tmax, stats=True)
        _same(st.Hits(*dask.compute(*got)), want)
        _same(st.RayStats(*dask.compute(*stats)), wstats)


def test_closest_point_lazy_equals_numpy(room):
    scene, accel = room
    P = np.random.default_rng(3).uniform(-1.2, 1.2, (2500, 3))
    with dask.config.set(scheduler="threads"):
        got = accel.closest_point(da.from_array(P, chunks=(1000, 3)), max_distance=0.5)
        assert all(isinstance(f, da.Array) for f in got)
        _same(st.ClosestPoints(*dask.compute(*got)), accel.closest_point(P, max_distance=0.5))


def test_cluster_queries_equal_numpy_and_ship_once(client, room, rays):
    scene, accel = room
    O, D, tmax = rays
    Od, Dd, Td = (da.from_array(a, chunks=(800,) + a.shape[1:]) for a in (O, D, tmax))
    _same(st.Hits(*dask.compute(*accel.intersect(Od, Dd, 0.0, Td))), accel.intersect(O, D, 0.0, tmax))
    # one origin (NumPy) for many Dask directions, per-ray Dask tmax
    np.testing.assert_array_equal(accel.occluded(O[0], Dd, tmax=Td).compute(), accel.occluded(O[0], D, tmax=tmax))
    np.testing.assert_array_equal(accel.count(Od, D, 0.0, 2.0).compute(), accel.count(O, D, 0.0, 2.0))
    # (n, 1, 3) rows of two axes, chunked on both
    O2, D2 = O.reshape(-1, 5, 3), D.reshape(-1, 5, 3)
    got = accel.count(da.from_array(O2, chunks=(100, 2, 3)), D2)
    assert got.shape == O2.shape[:2]
    np.testing.assert_array_equal(got.compute(), accel.count(O2, D2))
    copies = _dask.transfers(accel, client)
    assert sorted(copies.values()) == [1, 1], copies  # once per worker, however many chunks and calls


def test_kdtree_query(client):
    rng = np.random.default_rng(3)
    tree = KDTree(rng.random((500, 3)))
    x = rng.random((1200, 3))
    xd = da.from_array(x, chunks=(250, 3))
    for k in (1, 4, [1, 3]):
        got = tree.query(xd, k=k)
        assert isinstance(got[0], da.Array)
        _same(tuple(dask.compute(*got)), tree.query(x, k=k))
    assert sorted(_dask.transfers(tree, client).values()) == [1, 1]
    _dask.forget(tree, client)  # the workers drop their copies; the next query ships it again
    assert _dask.transfers(tree, client) == {}
    np.testing.assert_array_equal(tree.query(xd)[1].compute(), tree.query(x)[1])
    assert sorted(_dask.transfers(tree, client).values()) == [1, 1]


def test_bad_arguments_fail_at_once(room):
    scene, accel = room
    D = da.zeros((10, 3), chunks=5)
    with pytest.raises(ValueError, match="origins"):
        accel.intersect(da.zeros((10, 4), chunks=5), D)
    with pytest.raises(ValueError, match="broadcast"):
        accel.intersect(np.zeros((7, 3)), D)


def test_saved_structure_file_route(client, room, rays, tmp_path):
    scene, accel = room
    O, D, _ = rays
    path = tmp_path / "room.npz"
    accel.save(path)
    loaded = st.load_structure(path)
    _dask.ship(loaded, client, path=path)
    np.testing.assert_array_equal(loaded.count(da.from_array(O, chunks=1000), D).compute(), accel.count(O, D))
    assert sorted(_dask.transfers(loaded, client).values()) == [1, 1]  # each worker read the file once
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a structure")
    _dask.ship(loaded, client, path=bad)
    with pytest.raises(ValueError, match="cannot read the structure file.*broken.npz"):
        loaded.count(da.from_array(O, chunks=1000), D).compute()


def test_render_in_tiles_equals_local(client, room):
    scene, accel = room
    cam = st.Camera.default_for(scene, 40, 30)
    want, wstats = st.render(accel, cam)
    got, stats = st.render(accel, cam, client=client, tile_rows=7)
    np.testing.assert_array_equal(got, want)
    assert stats["tiles"] == 5 and stats["primary_rays"] == wstats["primary_rays"]
    assert stats["shadow_rays"] == wstats["shadow_rays"]


def test_cli_render_dask(client, room, tmp_path):
    scene, accel = room
    local, remote = tmp_path / "local.png", tmp_path / "dask.png"
    assert main(["render", "cornell", "-o", str(local), "--size", "40x30"]) == 0
    assert main(["render", "cornell", "-o", str(remote), "--size", "40x30", "--tile-rows", "8",
                 "--dask", client.scheduler.address]) == 0
    np.testing.assert_array_equal(np.asarray(Image.open(remote)), np.asarray(Image.open(local)))


def _slow_rays(block):
    time.sleep(0.1)  # long enough for a worker to die in the middle of the job
    return block


def test_worker_killed_mid_job_gives_identical_result(client, room, rays):
    scene, accel = room
    O, D, _ = rays
    want = accel.intersect(O, D)
    Dd = da.from_array(D, chunks=(150, 3)).map_blocks(_slow_rays, dtype=D.dtype)  # 20 chunks, ~1 s on 2 workers
    pids = client.run(os.getpid)
    victim = sorted(pids)[0]
    timer = threading.Timer(0.3, os.kill, (pids[victim], signal.SIGKILL))
    timer.start()
    got = dask.compute(*accel.intersect(O, Dd))
    timer.join()
    _same(st.Hits(*got), want)
    assert victim not in client.scheduler_info()["workers"]  # it really died (its nanny starts another)
