"""The simulated world: ray-castable geometry, scatterers and materials, dynamic actors, procedural layouts.

* :mod:`.geometry` — :class:`Primitives` (boxes, vertical cylinders, horizontal planes; ray cast).
* :mod:`.scatterers` — :class:`Scatterers`, ``MATERIALS``, surface samplers, :func:`reflectivity`.
* :mod:`.actors` — :class:`Pedestrian`, :class:`MovingCar`.
* :mod:`.scene` — :class:`Scene` (static + dynamic world, planning and radar/LiDAR views).
* :mod:`.layouts` — :func:`make_scene` (indoor room / corridor / hall, outdoor street), :func:`scene_from_primitives`.
"""

from unrio.sim.world.actors import MovingCar, Pedestrian
from unrio.sim.world.geometry import Primitives
from unrio.sim.world.layouts import INDOOR_LAYOUTS, SCENE_KINDS, make_scene, scene_from_primitives
from unrio.sim.world.scatterers import (
    MATERIAL_RF,
    MATERIALS,
    Scatterers,
    corner_scatterers,
    reflectivity,
    specular_amplitude,
)
from unrio.sim.world.scene import Scene

__all__ = ["INDOOR_LAYOUTS", "MATERIALS", "MATERIAL_RF", "specular_amplitude", "SCENE_KINDS", "MovingCar", "Pedestrian", "Primitives", "Scatterers",
           "Scene", "corner_scatterers", "make_scene", "reflectivity", "scene_from_primitives"]
