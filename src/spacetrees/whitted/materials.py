"""Materials (one per geometry) and lights of the Whitted ray tracer.

A :class:`Material` holds the terms of Whitted's illumination model (T. Whitted, "An improved
illumination model for shaded display", *Communications of the ACM* 23(6), 1980): an ambient and a
Lambertian diffuse term, a Blinn-Phong specular highlight (J. F. Blinn, "Models of light reflection
for computer synthesized pictures", SIGGRAPH 1977), a mirror reflectivity, and a transparency with an
index of refraction whose split between reflected and refracted light follows Schlick's Fresnel
approximation (C. Schlick, "An inexpensive BRDF model for physically-based rendering", Computer
Graphics Forum 13(3), 1994). :class:`Materials` is the per-geometry table the tracer reads, filled
from a mesh file's materials (MTL colours through trimesh), from defaults, or set by hand.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from .._validate import as_float_array, check_float

_PALETTE = np.array([
    [0.85, 0.85, 0.82], [0.80, 0.30, 0.25], [0.30, 0.55, 0.85], [0.35, 0.70, 0.40], [0.90, 0.75, 0.30],
    [0.65, 0.45, 0.80], [0.40, 0.75, 0.75], [0.85, 0.55, 0.35], [0.60, 0.60, 0.60], [0.75, 0.40, 0.60],
])


def _colour(value, name):
    c = as_float_array(value, name).reshape(-1)
    if c.size == 1:
        c = np.repeat(c, 3)
    if c.shape != (3,) or (c < 0).any():
        raise ValueError(f"{name} must be one number or 3 numbers >= 0, got {value!r}")
    return tuple(float(x) for x in c)


@dataclass(frozen=True)
class Material:
    """The surface of one geometry.

    Parameters
    ----------
    diffuse : (3,) float
        Diffuse (Lambertian) colour, linear RGB in [0, 1] (one number: grey).
    ambient : float
        Ambient term, as a fraction of ``diffuse``.
    specular : float
        Weight of the Blinn-Phong highlight ``(n . h) ** shininess`` (white), >= 0.
    shininess : float
        Blinn-Phong exponent, > 0.
    reflectivity : float
        Mirror reflection weight in [0, 1].
    transparency : float
        Weight of the light passing through (refracted), in [0, 1]; ``reflectivity + transparency <= 1``.
        Of it, the Fresnel fraction (Schlick) is reflected and the rest refracted; all of it is
        reflected past the critical angle (total internal reflection).
    ior : float
        Index of refraction of the inside of the (closed) object, > 0; the outside is air (1.0).
    smooth : bool
        Shade with normals interpolated from the vertices (area-weighted) instead of the flat
        triangle normal.

    Raises
    ------
    ValueError, TypeError
        Naming the field and what was expected.
    """

    diffuse: tuple = (0.8, 0.8, 0.8)
    ambient: float = 0.1
    specular: float = 0.0
    shininess: float = 32.0
    reflectivity: float = 0.0
    transparency: float = 0.0
    ior: float = 1.5
    smooth: bool = False

    def __post_init__(self):
        object.__setattr__(self, "diffuse", _colour(self.diffuse, "diffuse"))
        for name, lo, hi in (("ambient", 0.0, 1.0), ("specular", 0.0, None), ("shininess", 1e-6, None),
                             ("reflectivity", 0.0, 1.0), ("transparency", 0.0, 1.0), ("ior", 1e-3, None)):
            value = check_float(name, getattr(self, name), lo)
            if hi is not None and value > hi:
                raise ValueError(f"{name} must lie in [{lo}, {hi}], got {value}")
            object.__setattr__(self, name, value)
        if self.reflectivity + self.transparency > 1 + 1e-12:
            raise ValueError(f"reflectivity + transparency must be <= 1, got {self.reflectivity} + {self.transparency}")
        if not isinstance(self.smooth, (bool, np.bool_)):
            raise TypeError(f"smooth must be a bool, got {type(self.smooth).__name__}")
        object.__setattr__(self, "smooth", bool(self.smooth))


#: Field names a material spec may set (``spacetrees render --material NAME:field=value,...``), with
#: short aliases.
FIELDS = tuple(f.name for f in fields(Material))
_ALIASES = {"colour": "diffuse", "color": "diffuse", "kd": "diffuse", "reflect": "reflectivity",
            "mirror": "reflectivity",
            "transparent": "transparency", "glass": "transparency", "ks": "specular", "ns": "shininess", "ni": "ior"}


def parse_material(text):
    """Parse a command-line material spec ``NAME:field=value,field=value`` (colours as ``r/g/b``).

    Returns
    -------
    (str, dict)
        The geometry name (or id, as a string) and the fields it sets.

    Examples
    --------
    >>> from spacetrees.whitted.materials import parse_material
    >>> parse_material("teapot:colour=0.9/0.2/0.1,mirror=0.3,smooth=1")
    ('teapot', {'diffuse': (0.9, 0.2, 0.1), 'reflectivity': 0.3, 'smooth': True})
    """
    name, sep, rest = text.partition(":")
    if not sep or not name or not rest:
        raise ValueError(f"material must look like NAME:field=value,..., got {text!r}")
    out = {}
    for item in rest.split(","):
        key, eq, value = item.partition("=")
        key = _ALIASES.get(key.strip().lower(), key.strip().lower())
        if not eq or key not in FIELDS:
            raise ValueError(f"material field {item!r}: fields are {', '.join(FIELDS)} (name=value)")
        try:
            if key == "diffuse":
                out[key] = tuple(float(x) for x in value.split("/"))
            elif key == "smooth":
                out[key] = value.strip().lower() in ("1", "true", "yes", "on")
            else:
                out[key] = float(value)
        except ValueError:
            raise ValueError(f"material field {key}: cannot read {value!r} as a number") from None
    return name, out


class MaterialArrays(NamedTuple):
    """The materials table as flat per-geometry arrays (what the tracer indexes with the hit's geometry id).

    Attributes
    ----------
    diffuse : (g, 3) float64
    ambient, specular, shininess, reflectivity, transparency, ior : (g,) float64
    smooth : (g,) bool
    """

    diffuse: np.ndarray
    ambient: np.ndarray
    specular: np.ndarray
    shininess: np.ndarray
    reflectivity: np.ndarray
    transparency: np.ndarray
    ior: np.ndarray
    smooth: np.ndarray


class Materials:
    """One :class:`Material` per geometry of a scene, addressed by geometry id or name.

    Parameters
    ----------
    names : sequence of str
        The scene's geometry names (``scene.names``).
    materials : sequence of Material or dict, optional
        Per geometry id, or ``{name or id: Material}``; geometries not given get a default diffuse
        material from a palette.

    Examples
    --------
    >>> import spacetrees as st
    >>> from spacetrees.whitted import Materials
    >>> scene = st.demo_scene("cornell")
    >>> mats = Materials(scene.names).set("tall", reflectivity=0.8)
    >>> mats["tall"].reflectivity, mats.arrays().reflectivity.tolist()
    (0.8, [0.0, 0.8, 0.0])
    """

    def __init__(self, names, materials=None):
        self.names = list(names)
        self._items = [Material(diffuse=tuple(_PALETTE[i % len(_PALETTE)])) for i in range(len(self.names))]
        if isinstance(materials, dict):
            for key, mat in materials.items():
                self[key] = mat
        elif materials is not None:
            materials = list(materials)
            if len(materials) > len(self.names):
                raise ValueError(f"materials has {len(materials)} entries for {len(self.names)} geometries")
            for i, mat in enumerate(materials):
                self[i] = mat

    def _index(self, key):
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if not 0 <= key < len(self.names):
                raise ValueError(f"geometry id {key} out of range [0, {len(self.names)})")
            return int(key)
        if isinstance(key, str):
            if key in self.names:
                return self.names.index(key)
            if key.isdigit():
                return self._index(int(key))
            raise ValueError(f"no geometry named {key!r}; geometries: {', '.join(self.names)}")
        raise TypeError(f"geometry must be an id or a name, got {type(key).__name__}")

    def __getitem__(self, key):
        return self._items[self._index(key)]

    def __setitem__(self, key, material):
        if isinstance(material, dict):
            material = Material(**material)
        if not isinstance(material, Material):
            raise TypeError(f"material must be a Material or a dict, got {type(material).__name__}")
        self._items[self._index(key)] = material

    def __len__(self):
        return len(self._items)

    def __iter__(self):
        return iter(self._items)

    def set(self, key, **changes):
        """Change some fields of the material of geometry ``key`` (id or name); returns ``self``.

        A key that names no geometry but is a prefix of some (``"floor"`` for ``floor_light`` and
        ``floor_dark``) sets all of those.
        """
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise ValueError(f"unknown material field(s) {sorted(unknown)}; fields: {', '.join(FIELDS)}")
        if isinstance(key, str) and key not in self.names and not key.isdigit():
            ids = [i for i, n in enumerate(self.names) if n.startswith(key)]
            if not ids:
                self._index(key)  # raises, naming the geometries
        else:
            ids = [self._index(key)]
        for i in ids:
            self._items[i] = replace(self._items[i], **changes)
        return self

    def arrays(self):
        """The table as :class:`MaterialArrays`."""
        items = self._items or [Material()]
        return MaterialArrays(
            np.array([m.diffuse for m in items], np.float64),
            *(np.array([getattr(m, f) for m in items], np.float64)
              for f in ("ambient", "specular", "shininess", "reflectivity", "transparency", "ior")),
            np.array([m.smooth for m in items], bool),
        )

    def __repr__(self):
        return f"Materials({dict(zip(self.names, self._items))})"


def _first_float(value, default):
    if value is None:
        return default
    if isinstance(value, (list, tuple, np.ndarray)):
        value = value[0] if len(value) else default
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


def material_from_trimesh(mat):
    """A :class:`Material` from a trimesh material (``SimpleMaterial`` from an MTL file, or a glTF
    ``PBRMaterial``), or ``None`` when it carries nothing usable.

    MTL fields: ``Kd`` (diffuse), ``Ks`` and ``Ns`` (highlight weight and exponent), ``d`` or ``Tr``
    (transparency ``1 - d``), ``Ni`` (index of refraction), ``illum`` 3, 5 or 7 (mirror reflection of
    weight ``mean(Ks)``, as the MTL specification's ray-traced reflection). glTF: ``baseColorFactor``
    (its alpha gives the transparency) and ``metallicFactor`` (reflectivity).
    """
    if mat is None:
        return None
    kwargs = {k.lower(): v for k, v in (getattr(mat, "kwargs", None) or {}).items()}
    simple = getattr(mat, "diffuse", None) is not None and not hasattr(mat, "baseColorFactor")
    if "kd" in kwargs or simple:
        kd = kwargs.get("kd")
        diffuse = (np.asarray(kd, float).reshape(-1)[:3] if kd is not None
                   else np.asarray(mat.diffuse, float).reshape(-1)[:3] / 255.0)
        ks = kwargs.get("ks")
        ks = float(np.mean(np.asarray(ks, float))) if ks is not None else 0.0
        ns = _first_float(kwargs.get("ns"), _first_float(getattr(mat, "glossiness", None), 32.0))
        d = _first_float(kwargs.get("d"), None)
        tr = _first_float(kwargs.get("tr"), None)
        transparency = 1.0 - d if d is not None else (tr if tr is not None else 0.0)
        ior = _first_float(kwargs.get("ni"), 1.5)
        illum = int(_first_float(kwargs.get("illum"), 2))
        reflectivity = ks if illum in (3, 5, 6, 7) else 0.0
        transparency = float(np.clip(transparency, 0, 1))
        reflectivity = float(np.clip(reflectivity, 0, 1 - transparency))
        return Material(diffuse=tuple(np.clip(diffuse, 0, 1)), specular=ks, shininess=max(ns, 1.0),
                        reflectivity=reflectivity, transparency=transparency, ior=ior if ior > 0 else 1.5)
    base = getattr(mat, "baseColorFactor", None)
    if base is not None:
        base = np.asarray(base, float).reshape(-1)
        if base.max() > 1:
            base = base / 255.0
        alpha = float(base[3]) if base.size > 3 else 1.0
        metal = _first_float(getattr(mat, "metallicFactor", None), 0.0)
        transparency = float(np.clip(1 - alpha, 0, 1))
        return Material(diffuse=tuple(np.clip(base[:3], 0, 1)), specular=0.3, transparency=transparency,
                        reflectivity=float(np.clip(metal, 0, 1 - transparency)))
    return None


def materials_from_file(path, scene=None):
    """Read the per-geometry materials of a mesh file (MTL colours of an OBJ, glTF materials) through trimesh.

    The geometries are taken in the order :meth:`spacetrees.Scene.from_trimesh` gives them ids, so the
    table matches ``spacetrees.load(path)``; geometries without a material get the default.

    Parameters
    ----------
    path : str or os.PathLike
    scene : Scene, optional
        The scene read from ``path`` (its names are used; default: read it).

    Returns
    -------
    Materials
    """
    import trimesh

    from ..scene import load

    path = os.fspath(path)
    if scene is None:
        scene = load(path)
    loaded = trimesh.load(path, process=False, force=None)
    found = []
    if isinstance(loaded, trimesh.Trimesh):
        found.append(getattr(loaded.visual, "material", None))
    elif isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            part = loaded.geometry[loaded.graph[node][1]]
            if not isinstance(part, trimesh.Trimesh) or len(part.faces) == 0:
                continue  # skipped by Scene.from_trimesh too
            found.append(getattr(part.visual, "material", None))
    table = Materials(scene.names)
    for gid, mat in enumerate(found[:len(scene.names)]):
        m = material_from_trimesh(mat)
        if m is not None:
            table[gid] = m
    return table


class PointLight(NamedTuple):
    """A point light (no fall-off, as in Whitted 1980).

    Attributes
    ----------
    position : (3,) float
    colour : (3,) float
        Intensity per channel.
    """

    position: tuple
    colour: tuple = (1.0, 1.0, 1.0)


class DirectionalLight(NamedTuple):
    """A light at infinity (the sun).

    Attributes
    ----------
    direction : (3,) float
        Direction the light travels (from the light towards the scene).
    colour : (3,) float
    """

    direction: tuple
    colour: tuple = (1.0, 1.0, 1.0)


def check_lights(lights):
    """Validate a sequence of lights; returns a list of (kind, (3,) vector, (3,) colour) with kind
    ``"point"`` or ``"directional"`` (directions normalised)."""
    if isinstance(lights, (PointLight, DirectionalLight)):
        lights = [lights]
    out = []
    for k, light in enumerate(lights):
        if isinstance(light, PointLight):
            pos = as_float_array(light.position, f"lights[{k}].position").reshape(-1)
            if pos.shape != (3,):
                raise ValueError(f"lights[{k}].position must have shape (3,), got {pos.shape}")
            out.append(("point", pos, np.array(_colour(light.colour, f"lights[{k}].colour"))))
        elif isinstance(light, DirectionalLight):
            d = as_float_array(light.direction, f"lights[{k}].direction").reshape(-1)
            if d.shape != (3,) or not np.linalg.norm(d) > 0:
                raise ValueError(f"lights[{k}].direction must be a non-zero 3-vector, got {light.direction!r}")
            out.append(("directional", d / np.linalg.norm(d), np.array(_colour(light.colour, f"lights[{k}].colour"))))
        else:
            raise TypeError(f"lights[{k}] must be a PointLight or DirectionalLight, got {type(light).__name__}")
    return out


def parse_light(text):
    """Parse a command-line light: ``point:x,y,z[:r,g,b]`` or ``sun:dx,dy,dz[:r,g,b]``.

    Examples
    --------
    >>> from spacetrees.whitted.materials import parse_light
    >>> parse_light("point:0,0,5:0.8,0.8,0.8")
    PointLight(position=(0.0, 0.0, 5.0), colour=(0.8, 0.8, 0.8))
    """
    parts = text.split(":")
    try:
        kind = parts[0].lower()
        vec = tuple(float(x) for x in parts[1].split(","))
        colour = tuple(float(x) for x in parts[2].split(",")) if len(parts) > 2 else (1.0, 1.0, 1.0)
        if len(colour) == 1:
            colour = colour * 3
        if len(vec) != 3 or len(colour) != 3 or kind not in ("point", "sun", "directional"):
            raise ValueError
    except (ValueError, IndexError):
        raise ValueError(f"light must look like point:x,y,z[:r,g,b] or sun:dx,dy,dz[:r,g,b], got {text!r}") from None
    return PointLight(vec, colour) if kind == "point" else DirectionalLight(vec, colour)
