"""``spacetrees bench``: build time, memory and ray throughput of every structure against Embree and Open3D.

For each scene the benchmark builds every registered structure (all but ``brute``, see
:func:`spacetrees.structures`) and the peers (:mod:`spacetrees.bench.peers`: Embree through
``embreex``, Open3D's ``RaycastingScene``), then traces the *same* float32-rounded rays with all of
them, in the same run, with the thread count stated per row (:mod:`~spacetrees.bench.rays`):

* ``coherent``: the pinhole camera rays of ``Camera.default_for(scene, W, H)`` (1024x1024 by default);
* ``incoherent``: random rays, origins uniform in the scene bounds, directions uniform on the sphere;
* ``shadow``: from every camera hit point (offset off the surface) towards a point light above the
  scene, ``tmax = 1``: an any-hit (``occluded``) query.

A structure is given the ray sets whose query is among its ``CAPABILITIES``. Reported per scene x
structure: build seconds (median of ``repeats`` builds when they are quick), bytes per triangle,
Mrays/s through the public API (``intersect`` / ``occluded``: validation and result packaging
included) and through the traversal kernel alone, mean nodes (or cells) visited and primitive tests
per ray (``stats=True`` on an evenly strided subset, so the timed runs carry no counters), the
cost-model estimate ``n*B + m*I`` with ``B`` and ``I`` fitted over every measured row
(:mod:`~spacetrees.bench.model`), ratios against Embree and Open3D, and agreement with Embree
(hit/miss mismatches, relative error of ``t``). Timings are medians of ``repeats`` runs after a
warm-up; the first (compiling or cache-loading) call of each structure is reported separately.

Results go to ``OUT/bench.json`` (machine description, configuration, every row and the cost model),
``OUT/bench.png`` (Mrays/s per scene and structure) and a plain text table on the terminal
(:mod:`~spacetrees.bench.report`).

Modules: :mod:`~spacetrees.bench.scenes` (scene specs), :mod:`~spacetrees.bench.rays` (ray sets),
:mod:`~spacetrees.bench.measure` (timing, agreement, rows), :mod:`~spacetrees.bench.measure_structures`
and :mod:`~spacetrees.bench.measure_peers`, :mod:`~spacetrees.bench.peers` (the peer adapters),
:mod:`~spacetrees.bench.model`, :mod:`~spacetrees.bench.machine`, :mod:`~spacetrees.bench.report`,
:mod:`~spacetrees.bench.plotting`, :mod:`~spacetrees.bench.progress`, :mod:`~spacetrees.bench.runner`
(configuration and run) and :mod:`~spacetrees.bench.command` (the command line).

``spacetrees bench --scaling`` runs the scaling study of :mod:`~spacetrees.bench.scaling` instead: build
time, memory and ns per ray of every structure against scene size, with fitted growth models.
"""

from __future__ import annotations

from .command import add_commands, config_from_args, main
from .machine import machine_info
from .measure import agreement, occlusion_agreement
from .measure_structures import WARMUP_RAYS
from .model import fit_cost_model
from .plotting import plot
from .rays import RAY_SETS, camera_rays, random_rays, shadow_rays, strided
from .report import format_report, write
from .runner import make_config, run
from .scaling import fit_build, fit_per_ray, run_scaling
from .scenes import DEFAULT_SCENES, QUICK_SCENES, default_meshes_dir, parse_scene_spec, resolve_scenes

__all__ = [
    "DEFAULT_SCENES", "QUICK_SCENES", "RAY_SETS", "WARMUP_RAYS", "add_commands", "agreement", "camera_rays",
    "config_from_args", "default_meshes_dir", "fit_build", "fit_cost_model", "fit_per_ray", "format_report",
    "machine_info", "main", "make_config", "occlusion_agreement", "parse_scene_spec", "plot", "random_rays",
    "resolve_scenes", "run", "run_scaling", "shadow_rays", "strided", "write"
]
