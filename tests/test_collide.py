"""Collision, distance, batched poses and self-collision against brute force and python-fcl.

The collision tests run in the default run (their kernels compile in ~40 s on one worker of the
2-core VM, cold); the distance tests, which compile the distance walk and its oracle, and the float32
trees (another build specialisation) are marked ``slow`` (``python -m pytest -q -m slow``).
"""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.collide import brute_collide, brute_distance


def _torus(R=1.0, r=0.3, nu=28, nv=14):
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    P = np.stack([(R + r * np.cos(V)) * np.cos(U), (R + r * np.cos(V)) * np.sin(U), r * np.sin(V)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return st.Scene(P, F)


def _sphere(radius=0.5):
    import trimesh

    m = trimesh.creation.icosphere(2, radius=radius)
    return st.Scene(m.vertices, m.faces)


def _pose(rng, center, spread=0.0):
    from scipy.spatial.transform import Rotation

    P = np.eye(4)
    P[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
    P[:3, 3] = np.asarray(center, float) + spread * rng.normal(size=3)
    return P


#: The lecture's five poses of the sphere's centre, then random ones near the torus.
CENTRES = [(1.7, 0, 0), (1.0, 0, 0), (1.81, 0, 0), (0, 0, 0), (5, 0, 0)]


@pytest.fixture(scope="module")
def scenes():
    return _torus(), _sphere()


@pytest.fixture(scope="module")
def trees(scenes):
    T, S = scenes
    return {vol: (st.build(T, "bvh", volume=vol, dtype="float64", max_leaf_size=4),
                  st.build(S, "bvh", volume=vol, dtype="float64", max_leaf_size=2)) for vol in ("aabb", "sphere", "obb")}


@pytest.fixture(scope="module")
def poses():
    rng = np.random.default_rng(0)
    out = []
    for c in CENTRES:
        P = np.eye(4)
        P[:3, 3] = c
        out.append(P)
    for k in range(40):
        ang = rng.uniform(0, 2 * np.pi)
        out.append(_pose(rng, (1.3 * np.cos(ang), 1.3 * np.sin(ang), 0.0), spread=0.25))
    return out


def _fcl_objects(scenes):
    fcl = pytest.importorskip("fcl")
    objs = []
    for s in scenes:
        m = fcl.BVHModel()
        m.beginModel(len(s.vertices), len(s.faces))
        m.addSubModel(np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int32))
        m.endModel()
        objs.append(fcl.CollisionObject(m, fcl.Transform()))
    return fcl, objs


def test_all_contacts_equal_brute_force_for_every_volume(trees, poses):
    hits = 0
    for k, P in enumerate(poses):
        a, b = trees["obb"]
        ref = brute_collide(a, b, pose_b=P)
        for vol, (a, b) in trees.items():
            res = st.collide(a, b, pose_b=P, contacts="all")
            assert res.pairs.dtype == np.int64 and res.pairs.shape[1] == 2
            np.testing.assert_array_equal(res.pairs, ref, err_msg=f"pose {k}, volume {vol}")
            first = st.collide(a, b, pose_b=P)
            assert first.hit == (len(ref) > 0) and len(first.pairs) == int(first.hit)
            if first.hit:
                assert tuple(first.pairs[0]) in set(map(tuple, ref.tolist()))
        hits += len(ref) > 0
    assert 10 < hits < len(poses)  # both outcomes are exercised


@pytest.mark.slow
def test_pose_of_a_is_relative(trees, poses):
    a, b = trees["obb"]
    rng = np.random.default_rng(4)
    for P in poses[5:15]:  # random poses (the lecture's symmetric ones have exactly touching pairs)
        Q = _pose(rng, rng.normal(size=3))
        np.testing.assert_array_equal(st.collide(a, b, Q, Q @ P, contacts="all").pairs,
                                      st.collide(a, b, pose_b=P, contacts="all").pairs)
        np.testing.assert_allclose(st.distance(a, b, Q, Q @ P).distance, st.distance(a, b, pose_b=P).distance,
                                   atol=1e-12)


def test_contacts_agree_with_fcl(scenes, trees, poses):
    fcl, (oa, ob) = _fcl_objects(scenes)
    a, b = trees["obb"]
    for P in poses:
        ob.setTransform(fcl.Transform(P[:3, :3], P[:3, 3]))
        res = fcl.CollisionResult()
        fcl.collide(oa, ob, fcl.CollisionRequest(num_max_contacts=100000, enable_contact=True), res)
        theirs = {(c.b1, c.b2) for c in res.contacts}
        assert set(map(tuple, st.collide(a, b, pose_b=P, contacts="all").pairs.tolist())) == theirs


@pytest.mark.slow
def test_distance_equals_brute_force_and_fcl(scenes, trees, poses):
    fcl, (oa, ob) = _fcl_objects(scenes)
    A, B = scenes
    for k, P in enumerate(poses):
        ref = brute_distance(trees["obb"][0], trees["obb"][1], pose_b=P)
        ob.setTransform(fcl.Transform(P[:3, :3], P[:3, 3]))
        fres = fcl.DistanceResult()
        fd = fcl.distance(oa, ob, fcl.DistanceRequest(enable_nearest_points=True), fres)
        for vol, (a, b) in trees.items():
            d = st.distance(a, b, pose_b=P)
            assert abs(d.distance - ref) <= 1e-12, (k, vol)
            if ref > 0:
                assert abs(d.distance - fd) <= 1e-9, (k, vol)
            assert d.pairs.shape == (1, 2)
            np.testing.assert_allclose(np.linalg.norm(d.point_a - d.point_b), d.distance, atol=1e-12)
            # the points lie on the reported triangles (world frame)
            ia, ib = d.pairs[0]
            ta = A.vertices[A.faces[ia]]
            tb = (P[:3, :3] @ B.vertices[B.faces[ib]].T).T + P[:3, 3]
            for p, tri in ((d.point_a, ta), (d.point_b, tb)):
                n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
                assert abs((p - tri[0]) @ n) / np.linalg.norm(n) < 1e-9
            if ref == 0:
                assert st.collide(a, b, pose_b=P).hit
    a, b = trees["obb"]
    assert st.Collider(a, b).distance(poses[2]).distance == st.distance(a, b, pose_b=poses[2]).distance
    for bad in (np.diag([2.0, 1, 1, 1]), np.full((4, 4), np.nan), np.eye(3)):
        with pytest.raises(ValueError, match="pose_a"):
            st.distance(a, b, pose_a=bad)


@pytest.mark.slow
def test_triangle_distance_against_sampling():
    """tri/tri distance on random triangle pairs against a dense sampling of both triangles."""
    rng = np.random.default_rng(8)
    w = np.linspace(0, 1, 41)
    U, V = np.meshgrid(w, w)
    keep = (U + V) <= 1
    bary = np.stack([1 - U[keep] - V[keep], U[keep], V[keep]], -1)
    for _ in range(20):
        ta, tb = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)) + rng.normal(size=3)
        a = st.build(st.Scene(ta, [[0, 1, 2]]), "bvh", volume="obb", dtype="float64")
        b = st.build(st.Scene(tb, [[0, 1, 2]]), "bvh", volume="obb", dtype="float64")
        d = st.distance(a, b).distance
        pa, pb = bary @ ta, bary @ tb
        from scipy.spatial import cKDTree

        sampled = cKDTree(pb).query(pa)[0].min()
        hit = st.collide(a, b).hit
        assert d <= sampled + 1e-12
        assert (d == 0.0) == hit
        if not hit:
            assert sampled - d < 0.1  # the sampling's resolution


def test_collide_many_matches_single_calls(trees, poses):
    a, b = trees["obb"]
    P = np.array(poses)
    out = st.collide_many(a, b, P, threads=2)
    assert out.dtype == np.bool_ and out.shape == (len(P),)
    np.testing.assert_array_equal(out, [st.collide(a, b, pose_b=Q).hit for Q in P])
    Q = _pose(np.random.default_rng(2), (0.3, 0.1, 0))
    np.testing.assert_array_equal(st.collide_many(a, b, Q @ P, pose_a=Q), out)
    assert st.collide_many(a, b, np.zeros((0, 4, 4))).shape == (0,)


def _cloth():
    """A folded strip: a grid whose far half is bent back through its near half (self-intersecting)."""
    n = 12
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    z = np.zeros_like(x)
    fold = x > 0.5
    ang = 2.8
    xr = 0.5 + (x - 0.5) * np.cos(ang)
    zr = (x - 0.5) * np.sin(ang)
    V = np.stack([np.where(fold, xr, x), y, np.where(fold, zr - 0.05 * np.sin(7 * y), z)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return st.Scene(V, F)


def test_self_collision_excludes_neighbours():
    scene = _cloth()
    acc = st.build(scene, "bvh", volume="obb", dtype="float64", max_leaf_size=3)
    res = st.self_collide(acc)
    ref = brute_collide(acc, acc)
    F = scene.faces
    ref = {(int(i), int(j)) for i, j in ref.tolist()
           if i < j and not set(F[i].tolist()) & set(F[j].tolist())}
    assert res.hit and set(map(tuple, res.pairs.tolist())) == ref and len(res.pairs) == len(ref)
    assert np.all(res.pairs[:, 0] < res.pairs[:, 1])
    assert st.self_collide(acc, contacts="first").pairs.shape == (1, 2)
    torus = st.build(_torus(), "bvh", volume="obb", dtype="float64")
    assert not st.self_collide(torus).hit  # a closed surface meets only its neighbours


def test_bad_input_names_the_argument(trees):
    a, b = trees["obb"]
    scaled = np.diag([2.0, 1, 1, 1])
    nan = np.eye(4)
    nan[0, 3] = np.nan
    shear = np.eye(4)
    shear[0, 1] = 0.5
    mirror = np.diag([-1.0, 1, 1, 1])
    for bad in (scaled, nan, shear, mirror):
        with pytest.raises(ValueError, match="pose_b"):
            st.collide(a, b, pose_b=bad)
        with pytest.raises(ValueError, match="pose_a"):
            st.collide(a, b, pose_a=bad, contacts="all")
        with pytest.raises(ValueError, match="poses_b"):
            st.collide_many(a, b, bad[None])
    with pytest.raises(ValueError, match="pose_b"):
        st.collide(a, b, pose_b=np.eye(3))
    with pytest.raises(ValueError, match="poses_b"):
        st.collide_many(a, b, np.eye(4))
    with pytest.raises(ValueError, match="contacts"):
        st.collide(a, b, contacts="some")
    with pytest.raises(TypeError, match="b must be"):
        st.collide(a, st.build(st.Scene(np.eye(3), [[0, 1, 2]]), "grid"))
    with pytest.raises(TypeError, match="pose_a"):
        st.collide(a, b, pose_a="identity")
    col = st.Collider(a, b)
    for bad in (scaled, nan, shear, mirror, np.eye(3), np.zeros((4, 4, 1))):
        with pytest.raises(ValueError, match="pose_b"):
            col(bad)
    with pytest.raises(ValueError, match="pose_a"):
        col(np.eye(4), scaled)
    with pytest.raises(ValueError, match="contacts"):
        st.Collider(a, b, contacts="some")
    with pytest.raises(TypeError, match="b must be"):
        st.Collider(a, st.build(st.Scene(np.eye(3), [[0, 1, 2]]), "grid"))


def test_collider_answers_as_collide(trees, poses):
    a, b = trees["obb"]
    first, every = st.Collider(a, b), st.Collider(a, b, contacts="all")
    for k, P in enumerate(poses):
        ref = st.collide(a, b, pose_b=P, contacts="all")
        got = first(P)
        assert got.hit == ref.hit and got.pairs.shape == (int(ref.hit), 2) and got.pairs.dtype == np.int64
        if got.hit:
            assert tuple(got.pairs[0]) in set(map(tuple, ref.pairs.tolist()))
        np.testing.assert_array_equal(every(P).pairs, ref.pairs)
        if k >= len(CENTRES):  # random poses (the lecture's symmetric ones have exactly touching pairs)
            Q = _pose(np.random.default_rng(5), (0.2, 0.1, -0.3))
            np.testing.assert_array_equal(every(Q @ P, Q).pairs, ref.pairs)


def test_any_pose_layout_and_dtype(trees, poses):
    a, b = trees["obb"]
    P = poses[0]  # shallow contact
    strided = np.zeros((4, 8))
    strided[:, ::2] = P
    ref = st.collide(a, b, pose_b=P, contacts="all").pairs
    assert len(ref)
    col = st.Collider(a, b)
    for Q in (np.asfortranarray(P), strided[:, ::2], P.astype(np.float32), P.tolist()):
        assert st.collide(a, b, pose_b=Q).hit and col(Q).hit
        np.testing.assert_array_equal(st.collide(a, b, pose_a=np.eye(4, dtype=np.float32), pose_b=Q,
                                                 contacts="all").pairs, ref)
    far = np.eye(4)
    far[0, 3] = 5.0
    miss = st.collide(a, b, pose_b=far)
    assert not miss.hit and miss.pairs.shape == (0, 2) and miss.pairs.dtype == np.int64
    assert not miss.pairs.flags.writeable  # one shared empty result
    assert col(far) == miss and st.collide(a, b, pose_b=far, contacts="all").pairs.shape == (0, 2)


@pytest.mark.slow
def test_float32_trees_answer_on_their_rounded_triangles(scenes, poses):
    T, S = scenes
    a32 = st.build(T, "bvh", volume="obb", max_leaf_size=4)  # float32 storage
    b32 = st.build(S, "bvh", volume="obb", max_leaf_size=2)
    rounded = [st.Scene(np.asarray(s.vertices, np.float32).astype(np.float64), s.faces) for s in (T, S)]
    a64 = st.build(rounded[0], "bvh", volume="obb", dtype="float64")
    b64 = st.build(rounded[1], "bvh", volume="obb", dtype="float64")
    for P in poses[:12]:
        np.testing.assert_array_equal(st.collide(a32, b32, pose_b=P, contacts="all").pairs,
                                      st.collide(a64, b64, pose_b=P, contacts="all").pairs)


def test_refitted_box_tree_collides_where_it_moved(scenes):
    T, S = scenes
    a = st.build(T, "bvh", volume="aabb", dtype="float64")
    b = st.build(S, "bvh", volume="aabb", dtype="float64")
    col = st.Collider(a, b)
    eye = np.eye(4)  # a plain 4x4 pose: the thin path, which trusts the buffers cached on the trees
    assert st.collide(a, b, pose_b=eye).hit == bool(len(brute_collide(a, b)))
    b.refit(np.asarray(S.vertices) + [5.0, 0.0, 0.0])
    assert not st.collide(a, b, pose_b=eye).hit and not st.collide(a, b, pose_b=eye, contacts="all").hit
    assert not st.collide(a, b).hit and not col().hit
    b.refit(np.asarray(S.vertices) + [1.7, 0.0, 0.0])  # back into the tube: the volumes must follow
    assert st.collide(a, b, pose_b=eye).hit and col(eye).hit  # before any call that refreshes the buffers
    ref = brute_collide(a, b)
    assert len(ref) and st.collide(a, b).hit and col().hit
    np.testing.assert_array_equal(st.collide(a, b, pose_b=eye, contacts="all").pairs, ref)
    np.testing.assert_array_equal(st.collide(a, b, contacts="all").pairs, ref)
