"""The atom engine: pure numpy + numba, no ROS. See README for the model.

Importing it changes nothing on disk: an entry point calls jit.prepare_cache() first (the CLI, the console
scripts, the tests' conftest, the study's workers)."""


from .model import BOND_LAWS, INTEGRATORS, Actuator, Component, Model
from .resources import packaged_scenes, resolve_scene
from .scene import build_model, load_scene, load_scene_text
from .state import Control, State
from .validate import SceneError
from .world import SimulationError, World

__all__ = ["BOND_LAWS", "INTEGRATORS", "Actuator", "Component", "Model", "SceneError", "build_model",
           "load_scene", "load_scene_text", "packaged_scenes", "resolve_scene", "Control", "State",
           "SimulationError", "World"]
