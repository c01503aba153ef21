"""The Whitted ray tracer: physics (mirrors, refraction, Snell, Fresnel, total internal reflection,
shadows), the caches (same image on and off), materials from MTL files, the command line, and the
Utah teapot."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import spacetrees as st
from spacetrees.cli import main
from spacetrees.teapot import CONTROL_POINTS, PATCHES, teapot
from spacetrees.whitted import (
    DirectionalLight, Material, Materials, PointLight, jittered_rays, materials_from_file, parse_light,
    parse_material, refract, refraction_cosine, render, schlick, whitted_scene,
)


def _quad(x0, x1, y0, y1, z, up=True):
    v = np.array([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)], float)
    f = np.array([(0, 1, 2), (0, 2, 3)] if up else [(0, 2, 1), (0, 3, 2)])
    return v, f


def _merge(parts):
    verts, faces, geom, off = [], [], [], 0
    for gid, (v, f) in enumerate(parts):
        verts.append(v)
        faces.append(f + off)
        geom.append(np.full(len(f), gid, np.int32))
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(geom)


@pytest.fixture(scope="session")
def small_whitted():
    scene, materials, lights = whitted_scene(teapot_subdivisions=3, sphere_subdivisions=2)
    return scene, materials, lights, st.build(scene, "bvh")


# ---------------------------------------------------------------- optics, unit by unit
def test_snell_fresnel_and_total_internal_reflection():
    rng = np.random.default_rng(1)
    theta = rng.uniform(0, np.pi / 2 - 1e-3, 200)
    N = np.tile([0.0, 0.0, 1.0], (200, 1))
    D = np.stack([np.sin(theta), np.zeros(200), -np.cos(theta)], 1)  # arriving from above
    cos_i = np.cos(theta)
    # air -> glass: sin(t) = sin(i) / 1.5, never total internal reflection
    cos_t, tir = refraction_cosine(cos_i, np.full(200, 1 / 1.5))
    T = refract(D, N, cos_i, np.full(200, 1 / 1.5), cos_t)
    assert not tir.any()
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(np.hypot(T[:, 0], T[:, 1]), np.sin(theta) / 1.5, atol=1e-12)
    assert (T[:, 2] < 0).all() and (T[:, 1] == 0).all()  # goes on through, in the plane of incidence
    # glass -> air: total internal reflection exactly beyond the critical angle asin(1/1.5)
    _, tir = refraction_cosine(cos_i, np.full(200, 1.5))
    np.testing.assert_array_equal(tir, np.sin(theta) * 1.5 > 1)
    assert tir.any() and (~tir).any()
    # Schlick: R0 = 0.04 at normal incidence for n = 1.5, 1 at grazing incidence and under TIR
    ior = np.full(3, 1.5)
    r = schlick(np.array([1.0, 0.0, 0.5]), np.array([1.0, 0.0, 0.5]), ior, np.array([True, True, False]),
                np.array([False, False, True]))
    np.testing.assert_allclose(r, [0.04, 1.0, 1.0])


def test_a_mirror_reflects():
    # a horizontal mirror at z = 0, a red ceiling at z = 4 facing down, the camera in between looking down
    v, f, g = _merge([_quad(-10, 10, -10, 10, 0.0), _quad(-10, 10, -10, 10, 4.0, up=False)])
    scene = st.Scene(v, f, g, ["mirror", "ceiling"])
    accel = st.build(scene, "bvh")
    cam = st.Camera((0, 0, 2), (0, 0, 0), up=(0, 1, 0), fov=30, width=9, height=9)
    lights = [PointLight((3.0, 0.0, 1.0))]
    mats = Materials(scene.names, [Material(diffuse=0.0, ambient=0.0, reflectivity=1.0),
                                   Material(diffuse=(1.0, 0.0, 0.0), ambient=0.0)])
    img, stats = render(accel, cam, mats, lights, depth=1)
    centre = img[4, 4].astype(int)
    assert centre[0] > 100 and centre[1] == 0 and centre[2] == 0  # the red ceiling, seen in the mirror
    assert stats["reflected_rays"] == 81
    img0, _ = render(accel, cam, mats, lights, depth=0)  # no recursion: a black mirror
    assert (img0 == 0).all()
    mats.set("mirror", reflectivity=0.0, diffuse=(0.0, 0.0, 1.0))
    img2, stats2 = render(accel, cam, mats, lights, depth=1)
    assert img2[4, 4, 2] > 100 and img2[4, 4, 0] == 0 and stats2["reflected_rays"] == 0


def test_a_glass_ball_refracts_and_inverts():
    # a ball lens (n = 1.5, focal length 1.5 r from its centre) in front of a wall red above, blue below:
    # seen through the ball the wall is upside down
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    wall_top = (np.array([(-20, 6, 0), (20, 6, 0), (20, 6, 20), (-20, 6, 20)], float), np.array([(0, 2, 1), (0, 3, 2)]))
    wall_low = (wall_top[0] - (0, 0, 20), wall_top[1])
    v, f, g = _merge([(np.asarray(ball.vertices), np.asarray(ball.faces)), wall_top, wall_low])
    scene = st.Scene(v, f, g, ["ball", "red", "blue"])
    accel = st.build(scene, "bvh")
    cam = st.Camera((0, -6, 0), (0, 0, 0), up=(0, 0, 1), fov=24, width=41, height=41)
    mats = Materials(scene.names, [Material(diffuse=1.0, ambient=0.0, transparency=1.0, ior=1.5, smooth=True),
                                   Material(diffuse=(1, 0, 0), ambient=1.0), Material(diffuse=(0, 0, 1), ambient=1.0)])
    img, stats = render(accel, cam, mats, [PointLight((0, -6, 30))], depth=4, min_weight=0.0)
    img = img.astype(int)
    above_in, below_in = img[14, 20], img[26, 20]  # inside the ball's outline (radius ~ 9.5 px)
    above_out, below_out = img[2, 20], img[38, 20]  # the wall seen directly
    assert above_out[0] > 200 > above_out[2] and below_out[2] > 200 > below_out[0]
    assert above_in[2] > above_in[0] and below_in[0] > below_in[2]  # inverted
    assert stats["refracted_rays"] > 0
    # light entering a sphere meets its far side at the refraction angle: no total internal
    # reflection inside a ball (up to the facets); inside a cube seen at an angle there is
    assert stats["total_internal_reflections"] <= 0.02 * stats["refracted_rays"]
    cube = trimesh.creation.box(extents=(1.5, 1.5, 1.5))
    cube.apply_transform(trimesh.transformations.rotation_matrix(0.6, (1, 1, 0)))
    v, f, g = _merge([(np.asarray(cube.vertices), np.asarray(cube.faces)), wall_top, wall_low])
    scene2 = st.Scene(v, f, g, ["cube", "red", "blue"])
    _, stats2 = render(st.build(scene2, "bvh"), cam, Materials(scene2.names, [mats[0], mats[1], mats[2]]),
                       [PointLight((0, -6, 30))], depth=4, min_weight=0.0)
    assert stats2["total_internal_reflections"] > 0.05 * stats2["refracted_rays"]


def test_shadows_point_and_directional():
    # a floor and a small roof above it, seen from straight above
    v, f, g = _merge([_quad(-5, 5, -5, 5, 0.0), _quad(-1, 1, -1, 1, 1.0)])
    scene = st.Scene(v, f, g, ["floor", "roof"])
    accel = st.build(scene, "bvh")
    cam = st.Camera((0, -0.01, 6), (0, 0, 0), up=(0, 1, 0), fov=60, width=31, height=31)
    mats = Materials(scene.names, [Material(diffuse=1.0, ambient=0.1), Material(diffuse=(0.0, 1.0, 0.0), ambient=0.1)])
    # the roof's shadow from a point light at (0, 0, 3) reaches |x| < 1.5 on the floor, and the camera
    # sees the floor beside the roof from |x| = 1.2 on: x = 1.35 is in the shadow, x = 2 is lit
    xs = [int(cam.project([[x, 0.0, 0.0]])[0][0, 0]) for x in (1.35, 2.0)]
    img, stats = render(accel, cam, mats, [PointLight((0.0, 0.0, 3.0))], depth=0)
    shadowed, lit, roof = img[15, xs[0]].astype(int), img[15, xs[1]].astype(int), img[15, 15].astype(int)
    assert roof[1] > 200 and roof[0] == 0 and lit[0] > 200
    assert shadowed[0] == round(255 * 0.1 ** (1 / 2.2))  # ambient only
    assert stats["shadow_blocked"] > 0
    img_off, _ = render(accel, cam, mats, [PointLight((0.0, 0.0, 3.0))], depth=0, shadow_cache="off")
    np.testing.assert_array_equal(img, img_off)
    # a light straight down (the sun at noon) casts the shadow under the roof only: all visible floor is lit
    img_sun, stats_sun = render(accel, cam, mats, [DirectionalLight((0.0, 0.0, -1.0))], depth=0)
    assert img_sun[15, xs[0], 0] > 200 and stats_sun["shadow_blocked"] == 0
    # a slanted sun moves the shadow to one side only
    img_slant, stats_slant = render(accel, cam, mats, [DirectionalLight((1.0, 0.0, -1.0))], depth=0)
    xr = int(cam.project([[1.6, 0.0, 0.0]])[0][0, 0])
    xl = int(cam.project([[-1.6, 0.0, 0.0]])[0][0, 0])
    assert img_slant[15, xr, 0] < 100 < img_slant[15, xl, 0] and stats_slant["shadow_blocked"] > 0


# ---------------------------------------------------------------- caches: same image, counted work
@pytest.mark.parametrize("spp", [1, 4])
def test_caches_change_the_work_not_the_image(small_whitted, spp):
    scene, materials, lights, accel = small_whitted
    cam = st.Camera.default_for(scene, 48, 36)
    ref, s_off = render(accel, cam, materials, lights, depth=4, spp=spp, shadow_cache="off", primary_cache=False)
    assert s_off["shadow_traversals"] == s_off["shadow_rays"] and s_off["shadow_cache_hits"] == 0
    answered = {}
    for cache in ("triangle", "object"):
        img, s = render(accel, cam, materials, lights, depth=4, spp=spp, shadow_cache=cache, primary_cache=True,
                        cache_band=3)
        np.testing.assert_array_equal(img, ref)
        assert s["shadow_traversals"] + s["shadow_cache_hits"] == s["shadow_rays"]
        assert s["shadow_blocked"] == s_off["shadow_blocked"] and s["shadow_cache_hits"] <= s["shadow_blocked"]
        assert 0 < s["primary_cache_same"] <= s["primary_cache_hits"] <= s["primary_hits"]
        answered[cache] = s["shadow_cache_hits"]
    assert answered["object"] >= answered["triangle"] and answered["object"] > 0


def test_adaptive_cutoff_depth_and_supersampling(small_whitted):
    scene, materials, lights, accel = small_whitted
    cam = st.Camera.default_for(scene, 32, 24)
    _, deep = render(accel, cam, materials, lights, depth=6, min_weight=0.0)
    _, cut = render(accel, cam, materials, lights, depth=6, min_weight=0.2)
    secondary = lambda s: s["reflected_rays"] + s["refracted_rays"]  # noqa: E731
    assert secondary(cut) < secondary(deep) and cut["cut_by_weight"] > deep["cut_by_weight"] == 0
    _, d1 = render(accel, cam, materials, lights, depth=1, min_weight=0.0)
    assert d1["cut_by_depth"] > 0 and d1["generations"] == 2
    a, sa = render(accel, cam, materials, lights, depth=2, spp=4, seed=3)
    b, _ = render(accel, cam, materials, lights, depth=2, spp=4, seed=3)
    one, _ = render(accel, cam, materials, lights, depth=2, spp=1)
    np.testing.assert_array_equal(a, b)  # seeded
    assert sa["primary_rays"] == 4 * 32 * 24 and (a != one).any()
    assert np.abs(a.astype(int) - one.astype(int)).mean() < 12  # same picture, smoother edges
    # jittered samples stay inside their pixels (stratified for square counts)
    O, D, pix = jittered_rays(cam, (0, 24), 4, np.random.default_rng(0))
    xy, _ = cam.project(O[:1] + D * 10)
    assert (np.floor(xy[:, 0]) == pix % 32).all() and (np.floor(xy[:, 1]) == pix // 32).all()


# ---------------------------------------------------------------- materials
def test_materials_from_mtl_and_by_name(tmp_path):
    (tmp_path / "two.mtl").write_text(
        "newmtl red\nKd 0.8 0.1 0.1\nKs 0.5 0.5 0.5\nNs 50\nillum 3\n"
        "newmtl glass\nKd 0.9 0.9 0.9\nKs 1 1 1\nNs 200\nd 0.2\nNi 1.45\nillum 7\n")
    (tmp_path / "two.obj").write_text(
        "mtllib two.mtl\no a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n"
        "o b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nusemtl glass\nf 4 5 6\n")
    path = tmp_path / "two.obj"
    scene = st.load(path)
    mats = materials_from_file(path, scene)
    red, glass = mats["red"], mats["glass"]
    assert red.diffuse == (0.8, 0.1, 0.1) and red.shininess == 50 and red.reflectivity == 0.5
    assert glass.transparency == pytest.approx(0.8) and glass.ior == 1.45 and glass.shininess == 200
    assert glass.reflectivity + glass.transparency <= 1
    # the table follows the scene's geometry ids
    arr = mats.arrays()
    for gid, name in enumerate(scene.names):
        assert tuple(arr.diffuse[gid]) == mats[name].diffuse
    out = tmp_path / "r.png"
    assert main(["render", str(path), "--whitted", "-o", str(out), "--size", "24x18", "--depth", "2",
                 "--material", "red:mirror=0.2,colour=0.1/0.9/0.1", "--light", "point:0,0,5"]) == 0
    assert Image.open(out).size == (24, 18)


def test_material_validation():
    with pytest.raises(ValueError, match="reflectivity \\+ transparency"):
        Material(reflectivity=0.6, transparency=0.5)
    with pytest.raises(ValueError, match="ior"):
        Material(ior=0.0)
    with pytest.raises(ValueError, match="diffuse"):
        Material(diffuse=(1.0, 2.0))
    with pytest.raises(ValueError, match="fields are"):
        parse_material("teapot:shine=3")
    with pytest.raises(ValueError, match="NAME:field"):
        parse_material("teapot")
    with pytest.raises(ValueError, match="light must look like"):
        parse_light("spot:1,2,3")
    assert parse_light("sun:0,0,-1") == DirectionalLight((0.0, 0.0, -1.0), (1.0, 1.0, 1.0))
    mats = Materials(["floor_light", "floor_dark", "ball"])
    mats.set("floor", reflectivity=0.3)  # a prefix sets both floors
    assert mats["floor_dark"].reflectivity == mats["floor_light"].reflectivity == 0.3 and mats["ball"].reflectivity == 0
    with pytest.raises(ValueError, match="no geometry named"):
        mats.set("wall", reflectivity=0.1)
    with pytest.raises(ValueError, match="unknown material field"):
        mats.set("ball", colour=1)


def test_render_validation(small_whitted):
    scene, materials, lights, accel = small_whitted
    cam = st.Camera.default_for(scene, 8, 6)
    with pytest.raises(ValueError, match="shadow_cache"):
        render(accel, cam, materials, lights, shadow_cache="polygon")
    with pytest.raises(ValueError, match="depth"):
        render(accel, cam, materials, lights, depth=-1)
    with pytest.raises(TypeError, match="spp"):
        render(accel, cam, materials, lights, spp=1.5)
    with pytest.raises(TypeError, match="lights\\[0\\]"):
        render(accel, cam, materials, [(0, 0, 1)])
    with pytest.raises(ValueError, match="geometries"):
        render(accel, cam, Materials(["one"]), lights)


def test_cli_render_whitted(tmp_path, capsys):
    out = tmp_path / "w.png"
    assert main(["render", "whitted", "-o", str(out), "--size", "40x30", "--depth", "3", "--spp", "2",
                 "--compare-caches", "1"]) == 0
    assert Image.open(out).size == (40, 30)
    text = capsys.readouterr().out
    assert "shadow cache (object)" in text and "DIFFERS" not in text and text.count("identical") == 4
    assert main(["render", "whitted", "--material", "nope:mirror=1", "-o", str(out)]) == 2
    assert "no geometry named" in capsys.readouterr().err


# ---------------------------------------------------------------- the teapot
def test_teapot_is_newells():
    assert PATCHES.shape == (32, 16) and CONTROL_POINTS.shape == (306, 3) and PATCHES.max() == 305
    v, f = teapot(6)
    tri = v[f]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert (area > 0).all() and len(f) <= 64 * 36 and len(np.unique(f)) == len(v)
    np.testing.assert_allclose(v.min(axis=0), [-3.0, -2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(v.max(axis=0)[1:], [2.0, 3.15], atol=1e-9)
    # the patches' corner control points lie on a Bezier surface: every one is a vertex of the mesh
    corners = np.unique(CONTROL_POINTS[PATCHES[:, [0, 3, 12, 15]]].reshape(-1, 3), axis=0)
    dist = np.min(np.linalg.norm(v[None, :, :] - corners[:, None, :], axis=2), axis=1)
    assert dist.max() < 1e-9
    import trimesh

    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_winding_consistent and mesh.volume > 0  # outward normals
    assert len(teapot(12)[1]) > 3.5 * len(teapot(6)[1])
    with pytest.raises(ValueError, match="subdivisions"):
        teapot(0)


def test_stadium_holds_the_teapot():
    scene = st.demo_scene("stadium", triangles=20_000)
    assert "teapot" in scene.names
    g = scene.names.index("teapot")
    share = (scene.geom == g).mean()
    assert 0.8 < share < 1 and 15_000 < scene.n_triangles <= 20_000


@pytest.mark.parametrize("name", ["spacetrees.teapot", "spacetrees.whitted", "spacetrees.whitted.materials",
                                  "spacetrees.whitted.scene", "spacetrees.whitted.tracer"])
def test_examples(name):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted > 0, f"{result.failed} of {result.attempted} failed in {name}"


def test_real_mesh_without_its_mtl_file():
    """The Cornell box's OBJ names an MTL file that is not there: default materials, set by id."""
    from conftest import mesh_path

    path = mesh_path("cornell_box.obj")
    scene = st.load(path)
    mats = materials_from_file(path, scene)
    assert len(mats) == len(scene.names)
    mats.set(1, reflectivity=0.7).set("2", transparency=0.9, ior=1.5)
    accel = st.build(scene, "bvh")
    cam = st.Camera.default_for(scene, 32, 32)
    a, sa = render(accel, cam, mats, depth=3)
    b, _ = render(accel, cam, mats, depth=3, shadow_cache="off", primary_cache=False)
    np.testing.assert_array_equal(a, b)
    assert sa["reflected_rays"] > 0 and a.std() > 0
