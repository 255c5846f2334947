"""The virtual environment: wall geometry, contact and the desired wall force (Eq. 1).

- ``walls``: ``HalfPlane``, ``Polyline`` (segments too), ``Polygon``, ``Circle``; each ``probe``s a point;
  ``penetration`` over arrays of points and ``wall_outline`` / ``outline_normals`` for plots.
- ``scene``: ``Scene``, ``scene_from_dict`` / ``scene_from_toml_file``, and ``contact`` (the 1 kHz call);
  walls that move: ``scene_at`` (the static table at a time), ``moving_at``; ``scene_max_age_s`` (when a
  scene message is stale); ``scene_fields`` / ``scene_of_fields``: the scene as a ``Scene`` message's fields.
Pure computation apart from ``scene_from_toml_file``; no graph imports.
"""

from .scene import (DEFAULT_STIFFNESS_N_M, DEFAULT_THIN_WALL_DEPTH_M, MOTION_KEYS, WALL_TYPES, Contact, Scene, SceneError,
                    WallHit, contact, moving_at, read_scene_table, scene_at, scene_from_dict,
                    scene_max_age_s, scene_from_toml_file, scene_fields, scene_of_fields,
                    state_contact, wall_from_dict)
from .walls import Circle, HalfPlane, Polygon, Polyline, Wall, outline_normals, penetration, wall_outline

__all__ = [name for name in dir() if not name.startswith("_")]
