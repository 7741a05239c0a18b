"""Gymnasium tasks of pneumatic bending actuators.

The ids are registered by ``import pneugym`` (string entry points, see
:func:`pneugym.register_envs`); after it::

    env = gymnasium.make("PneuGym/BendReach-v0")            # pressure regulator, Box(-1, 1)
    env = gymnasium.make("PneuGym/ValveReach-v0")           # 3-way valve, Discrete(3)
    env = gymnasium.make("PneuGym/Track-v0")                # follow a moving target (track.py)
    env = gymnasium.make("PneuGym/ArmReach-v0")             # 2-3 actuators in series (arm.py)
    env = gymnasium.make("PneuGym/Robot-v0", robot="my_robot.toml")  # your network + MJCF (robot.py)
    envs = gymnasium.make_vec("PneuGym/BendReach-v0", num_envs=64,
                              vectorization_mode="vector_entry_point")  # one batched solve

Each takes ``config=PneuConfig(...)`` or ``config_file="my.toml"`` (docs/configuration.md)
and/or any PneuConfig field as a keyword
(``gym.make("PneuGym/BendReach-v0", fluid_model="longwave", actuator={"n_bladders": 6})``).
Episodes are truncated after ``max_episode_steps`` = 120 steps (6 s at 0.05 s per step;
Track: 160).

Modules: :mod:`~pneugym.envs.config` (PneuConfig), :mod:`~pneugym.envs.core` (the batched
simulation), :mod:`~pneugym.envs.reach` (single environments, whose docstrings are the
manual), :mod:`~pneugym.envs.vector` (vector environments), :mod:`~pneugym.envs.settings`
(the configuration file), :mod:`~pneugym.envs.rendering` (render-mode checks and frames),
:mod:`~pneugym.envs.physics` and :mod:`~pneugym.envs.tasks` (physics and task objects),
:mod:`~pneugym.envs.track` and :mod:`~pneugym.envs.arm` (the newer tasks, imported when made).
"""

from pneugym import DEFAULT_EPISODE_STEPS, ENV_IDS, register_envs
from pneugym.envs.config import PneuConfig, make_config
from pneugym.envs.reach import BendReachEnv, PneuReachEnv, ValveReachEnv
from pneugym.envs.rendering import DisplayError
from pneugym.envs.vector import BendReachVectorEnv, PneuReachVectorEnv, ValveReachVectorEnv

register_envs()  # again, in case the registry was cleared since ``import pneugym``

__all__ = [
    "BendReachEnv",
    "BendReachVectorEnv",
    "DEFAULT_EPISODE_STEPS",
    "DisplayError",
    "ENV_IDS",
    "PneuConfig",
    "PneuReachEnv",
    "PneuReachVectorEnv",
    "ValveReachEnv",
    "ValveReachVectorEnv",
    "make_config",
]
