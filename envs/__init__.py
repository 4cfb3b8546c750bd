"""Milk Factory, the benchmark game of VMA3C, as Gymnasium, PettingZoo and vector envs.

``import envs`` registers ``MilkFactory-v0`` with Gymnasium::

    import gymnasium, envs
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", comm_map="holder", error_rate=0.01)
    par = envs.parallel_env(preset="three-agent")      # PettingZoo ParallelEnv
    vec = envs.make_vec(16, preset="two-agent")         # numpy-batched VectorEnv
"""

from gymnasium.envs.registration import register, registry

from envs.config import COMM_MAPS, OBSERVATIONS, PRESETS, GameConfig, make_config
from envs.engine import ACTION_NAMES, STATUS_NAMES, MilkFactoryEngine
from envs.gym_env import MilkFactoryEnv
from envs.parallel import MilkFactoryParallelEnv, parallel_env
from envs.scripted import ScriptedPolicy
from envs.validation import ConfigError
from envs.vector import MilkFactoryVectorEnv, make_vec

ENV_ID = "MilkFactory-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="envs.gym_env:MilkFactoryEnv",
        vector_entry_point="envs.vector:MilkFactoryVectorEnv",
        max_episode_steps=None,
        disable_env_checker=False,
    )

__all__ = [
    "ACTION_NAMES",
    "COMM_MAPS",
    "ENV_ID",
    "OBSERVATIONS",
    "PRESETS",
    "STATUS_NAMES",
    "ConfigError",
    "GameConfig",
    "MilkFactoryEngine",
    "MilkFactoryEnv",
    "MilkFactoryParallelEnv",
    "MilkFactoryVectorEnv",
    "ScriptedPolicy",
    "make_config",
    "make_vec",
    "parallel_env",
]
