"""Scene configuration: the TOML schema, loading, overrides and validation."""

from .loading import SceneError, list_shipped_scenes, load_scene, scene_to_toml, configs_dir
from .schema import Scene

__all__ = ["Scene", "SceneError", "load_scene", "list_shipped_scenes", "scene_to_toml", "configs_dir"]
