"""The bench's scenes: specs such as ``sphere:triangles=20000``, real meshes, and their loading."""

from __future__ import annotations

import os
from pathlib import Path

DEFAULT_SCENES = ("sphere", "stadium", "uniform", "soup", "meshes")
QUICK_SCENES = ("sphere:triangles=20000", "stadium:triangles=20000", "uniform:objects=512", "soup:triangles=20000")
MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


def default_meshes_dir():
    """``$SPACETREES_MESHES``, else ``../shared/meshes`` next to the project root (or the working directory).

    Returns
    -------
    str
    """
    env = os.environ.get("SPACETREES_MESHES")
    if env:
        return env
    root = Path(__file__).resolve().parents[3]  # src/spacetrees/bench/scenes.py -> the project
    if (root / "pyproject.toml").exists():
        return str((root / ".." / "shared" / "meshes").resolve())
    return str((Path.cwd() / ".." / "shared" / "meshes").resolve())


def _parse_value(text):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_scene_spec(spec):
    """Split a scene spec into its name and parameters.

    Parameters
    ----------
    spec : str
        ``name`` or ``name:key=value:key=value`` (values parsed as int, else float, else kept as text).

    Returns
    -------
    name : str
    kwargs : dict
        ``"sphere:triangles=20000:seed=1"`` -> ``("sphere", {"triangles": 20000, "seed": 1})``.

    Raises
    ------
    ValueError
        For a parameter that is not ``key=value``.
    """
    name, *params = spec.split(":")
    kwargs = {}
    for p in params:
        if "=" not in p:
            raise ValueError(f"scene parameter {p!r} of {spec!r} must look like key=value")
        key, value = p.split("=", 1)
        kwargs[key] = _parse_value(value)
    return name, kwargs


def resolve_scenes(specs, meshes_dir):
    """Expand scene specs into ``(label, family, loader, source)`` tuples.

    A spec is a built-in scene name with optional ``:key=value`` parameters, ``meshes`` (every mesh
    file in ``meshes_dir``, skipped when the folder is absent), the stem of a file in ``meshes_dir``
    (``bunny``), or a path to a mesh file.

    Parameters
    ----------
    specs : sequence of str
    meshes_dir : str or None

    Returns
    -------
    scenes : list of (str, str, callable, str)
        Label, family (the built-in scene's name, or ``"meshes"``), a function that loads the
        :class:`~spacetrees.Scene`, and where it comes from; the first of equal labels only.
    notes : list of str
        What was skipped and why.

    Raises
    ------
    ValueError
        For a spec that is none of the above.
    """
    from ..demo import demo_scene, demo_scenes
    from ..scene import load

    out, notes = [], []
    folder = Path(meshes_dir) if meshes_dir else None
    available = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_EXTENSIONS) \
        if folder is not None and folder.is_dir() else []
    for spec in specs:
        name, kwargs = parse_scene_spec(spec)
        if name in demo_scenes():
            out.append((spec, name, (lambda n=name, k=kwargs: demo_scene(n, **k)), f"demo_scene({spec!r})"))
        elif name == "meshes":
            if not available:
                notes.append(f"real meshes skipped: no mesh files in {meshes_dir!r}")
            for p in available:
                out.append((p.stem, "meshes", (lambda p=p: load(p)), str(p)))
        elif any(p.stem == name for p in available):
            p = next(p for p in available if p.stem == name)
            out.append((p.stem, "meshes", (lambda p=p: load(p)), str(p)))
        elif Path(spec).suffix.lower() in MESH_EXTENSIONS:
            out.append((Path(spec).stem, "meshes", (lambda p=spec: load(p)), spec))
        else:
            raise ValueError(f"unknown scene {spec!r}: not a built-in scene ({', '.join(demo_scenes())}), "
                             f"'meshes', a mesh in {meshes_dir!r} or a mesh file")
    seen, unique = set(), []
    for item in out:
        if item[0] not in seen:
            seen.add(item[0])
            unique.append(item)
    return unique, notes
