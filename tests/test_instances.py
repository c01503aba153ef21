"""``spacetrees.instances.Instances``: every ray query agrees with brute force on the flattened,
transformed scene; moving an object rebuilds only the top level; bad transforms are refused; the
``animate`` command."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.cli import main
from spacetrees.instances import Instances

from conftest import assert_agree, random_rays


def _pose(rng, scale=(0.5, 2.0), mirror=False):
    """A random affine pose: rotation, uniform scale (a mirror when asked), small shear, translation."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    m = np.eye(4)
    shear = np.eye(3)
    shear[0, 1] = 0.2
    m[:3, :3] = q @ shear * rng.uniform(*scale)
    if mirror:
        m[:3, 0] *= -1
    m[:3, 3] = rng.uniform(-1.5, 1.5, 3)
    return m


@pytest.fixture(scope="module")
def parts():
    sphere = st.demo_scene("sphere", triangles=320)
    room = st.demo_scene("cornell")
    blob = st.demo_scene("stadium", triangles=3000)
    return sphere, room, st.build(blob, "bvh", dtype="float64"), st.build(sphere, "bvh")


@pytest.fixture(scope="module")
def scene(parts):
    sphere, room, blob, sphere32 = parts
    rng = np.random.default_rng(7)
    objects = [(sphere, _pose(rng)), (room, _pose(rng)), (sphere, _pose(rng, mirror=True)),
               (blob, _pose(rng, (0.01, 0.02))), (sphere32, None), (st.build(room, "grid"), _pose(rng))]
    objects += [(sphere, _pose(rng, (0.05, 0.2))) for _ in range(20)]  # a top level of several rows
    return Instances(objects, dtype="float64")


def _check(inst, n=500, seed=0):
    flat = inst.flatten()
    oracle = st.build(flat, "brute", dtype="float64")
    o, d = random_rays(flat, n, seed=seed)
    h = assert_agree(inst, oracle, o, d, rtol=1e-9, what="random rays", tie_rtol=1e-12)
    g = oracle.intersect(o, d)
    same = h.prim == g.prim
    assert same.mean() > 0.99
    # (float32 objects: normals from the unrounded object vertices, like the object's own hits)
    np.testing.assert_allclose(h.normal[same], g.normal[same], atol=1e-6)
    np.testing.assert_array_equal(h.geom[same], g.geom[same])
    base = inst.layout.prim_base
    np.testing.assert_array_equal(np.where(h.hit, base[h.instance] + h.object_prim, -1), h.prim)
    a = inst.intersect_all(o, d)
    np.testing.assert_array_equal(base[a.instance] + a.object_prim, a.prim)
    return o, d, h


def test_instances_agree_with_brute_on_the_flattened_scene(scene):
    assert len(scene) == 26 and len(scene.objects) == 5  # the same object given twice is stored once
    assert scene.info()["top_rows"] > 1
    o, d, h = _check(scene)
    assert h.hit.mean() > 0.15 and len(np.unique(h.instance[h.hit])) > 3
    # intervals, statistics, threads, one origin for many rays
    flat = scene.flatten()
    oracle = st.build(flat, "brute", dtype="float64")
    assert_agree(scene, oracle, o, d, tmin=0.5, tmax=2.0, rtol=1e-9, what="rays with an interval", tie_rtol=1e-12)
    hs, stats = scene.intersect(o, d, stats=True, threads=1)
    np.testing.assert_array_equal(hs.prim, h.prim)
    assert stats.nodes.shape == (len(o),) and (stats.tests[h.hit] > 0).all()
    one = scene.intersect(o[0], d[:7])
    np.testing.assert_array_equal(one.prim, oracle.intersect(o[0], d[:7]).prim)
    assert scene.occluder(o, d).shape == (len(o),)


def test_set_transform_moves_one_instance_and_only_the_top_level(scene, parts):
    bottom = scene.layout.nodes.copy(), scene.layout.tris.copy()
    before = scene.transforms
    rng = np.random.default_rng(11)
    for k in (0, 3, 25):
        scene.set_transform(k, _pose(rng))
    assert scene.update_seconds > 0
    np.testing.assert_array_equal(scene.layout.nodes, bottom[0])
    np.testing.assert_array_equal(scene.layout.tris, bottom[1])
    moved = scene.transforms
    assert not np.array_equal(moved[0], before[0]) and np.array_equal(moved[1], before[1])
    _check(scene, 400, seed=4)
    # moved far away: no ray of the old box meets it any more
    far = np.eye(4)
    far[:3, 3] = 1e3
    scene.set_transform(1, far)
    _check(scene, 300, seed=9)


def test_identity_instance_is_the_object(parts):
    sphere, room, blob, sphere32 = parts
    inst = Instances([(blob, None)])
    o, d = random_rays(blob.scene, 400, seed=3)
    h, g = inst.intersect(o, d), blob.intersect(o, d)
    np.testing.assert_array_equal(h.prim, g.prim)
    np.testing.assert_array_equal(h.t, g.t)  # same walk, same arithmetic
    np.testing.assert_allclose(h.normal, g.normal, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(inst.count(o, d), blob.count(o, d))


def test_empty_and_degenerate_cases(parts):
    sphere = parts[0]
    none = Instances([])
    h = none.intersect(np.zeros((3, 3)), [1.0, 0.0, 0.0])
    assert (h.prim == -1).all() and np.isinf(h.t).all() and (h.instance == -1).all()
    assert none.intersect_all(np.zeros((2, 3)), [0.0, 0.0, 1.0]).prim.dtype == np.int64
    hollow = Instances([(st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int)), None), (sphere, None)])
    assert hollow.intersect([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).instance == 1
    assert hollow.count(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)


def test_bad_transforms_and_objects(parts):
    sphere = parts[0]
    nan = np.eye(4)
    nan[0, 1] = np.nan
    proj = np.eye(4)
    proj[3, 2] = 1.0
    flat = np.eye(4)
    flat[2, 2] = 0.0
    for bad, match in ((nan, r"transforms\[1\] must be finite"), (proj, "affine"), (flat, "invertible"),
                       (np.eye(3), r"\(4, 4\)")):
        with pytest.raises(ValueError, match=match):
            Instances([(sphere, None), (sphere, bad)])
    with pytest.raises(TypeError, match="object"):
        Instances([(42, None)])
    with pytest.raises(TypeError, match="pair"):
        Instances([sphere])
    inst = Instances([(sphere, None)])
    with pytest.raises(ValueError, match="transform"):
        inst.set_transform(0, nan)
    with pytest.raises(IndexError):
        inst.set_transform(1, None)
    with pytest.raises(ValueError, match="directions"):
        inst.intersect(np.zeros((2, 3)), np.zeros((2, 2)))


def test_cli_animate(tmp_path, capsys):
    out = tmp_path / "a.gif"
    assert main(["animate", "-o", str(out), "--frames", "3", "--size", "40x30", "--triangles", "3000"]) == 0
    text = capsys.readouterr().out
    assert "refit" in text and "rebuild" in text and "instances" in text and out.exists()
    from PIL import Image

    with Image.open(out) as gif:
        assert gif.n_frames == 3 and gif.size == (40, 30)
    assert main(["animate", "-o", str(tmp_path / "a.png"), "--frames", "2"]) == 2


def test_examples():
    import doctest

    import spacetrees.instances as module
    import spacetrees.instances._cli as cli

    for m in (module, cli):
        result = doctest.testmod(m, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.attempted and result.failed == 0


def test_blocks_and_render_with_the_shadow_cache(scene):
    from spacetrees.render import render

    flat = scene.flatten()
    o, d = random_rays(flat, 400, seed=21)
    hit = scene.intersect(o, d)
    assert scene.blocks(o, d, hit.prim).tolist() == hit.hit.tolist()
    other = np.where(hit.hit, (hit.prim + 1) % flat.n_triangles, -1)
    oracle = st.build(flat, "brute", dtype="float64")
    np.testing.assert_array_equal(scene.blocks(o, d, other), oracle.blocks(o, d, other))
    with pytest.raises(ValueError, match="prims"):
        scene.blocks(o, d, np.full(len(o), flat.n_triangles))
    room = st.demo_scene("cornell")
    placed = Instances([(room, None)])
    cam = st.Camera.default_for(room, 32, 24)
    lights = st.default_lights(room)
    cached, stats = render(placed, cam, lights=lights)
    plain, _ = render(placed, cam, lights=lights, shadow_cache=False)
    np.testing.assert_array_equal(cached, render(st.build(room, "bvh"), cam, lights=lights)[0])
    np.testing.assert_array_equal(cached, plain)
    assert stats["shadow_cache_hits"] > 0
