"""Controllers in the loop, without ROS: an in-process API, an MLP policy, scripted servos, tasks, training."""
from .env import Env, Observation
from .mlp import MLP
from .scripted import Script, ScriptedController, ScriptedRun, ScriptError
from .tasks import PushTask

__all__ = ["Env", "Observation", "MLP", "PushTask", "Script", "ScriptedController", "ScriptedRun", "ScriptError"]
