"""Controllers in the loop, without ROS: an in-process API, a small MLP policy, tasks, training."""
from .env import Env, Observation
from .mlp import MLP
from .tasks import PushTask

__all__ = ["Env", "Observation", "MLP", "PushTask"]
