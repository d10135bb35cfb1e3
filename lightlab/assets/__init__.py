"""Built-in assets (objects, material presets, HDR environment maps) and their loaders.

The files live in ``scenes/`` (rebuilt by ``tools/build_assets.py``); set
``LIGHTLAB_SCENES`` to use another folder.
"""

from lightlab.assets.envmaps import builtin_envmap_names, envmap_info, envmap_path, scenes_root
from lightlab.assets.library import builtin_object_names, load_builtin_object, load_mesh_object
from lightlab.assets.materials import material_preset_names, resolve_material

__all__ = [
    "builtin_envmap_names", "envmap_info", "envmap_path", "scenes_root",
    "builtin_object_names", "load_builtin_object", "load_mesh_object",
    "material_preset_names", "resolve_material",
]
