"""A Whitted ray tracer (reflection, refraction with Fresnel weights and total internal reflection,
hard shadows) over any structure, with the lecture's shadow object caching and last-hit caching; its
materials, lights and the built-in ``whitted`` scene.

Examples
--------
>>> import spacetrees as st
>>> from spacetrees import whitted
>>> scene, materials, lights = whitted.whitted_scene(teapot_subdivisions=2, sphere_subdivisions=1)
>>> image, stats = whitted.render(st.build(scene, "bvh"), st.Camera.default_for(scene, 16, 12), materials, lights)
>>> image.shape
(12, 16, 3)
"""

from .materials import (
    DirectionalLight, Material, MaterialArrays, Materials, PointLight, material_from_trimesh, materials_from_file,
    parse_light, parse_material,
)
from .scene import whitted_scene
from .tracer import jittered_rays, refract, refraction_cosine, render, schlick

__all__ = [
    "DirectionalLight", "Material", "MaterialArrays", "Materials", "PointLight", "jittered_rays",
    "material_from_trimesh", "materials_from_file", "parse_light", "parse_material", "refract", "refraction_cosine",
    "render", "schlick", "whitted_scene",
]
