"""pneugym: viscous-compressible gas flow in miniaturized pneumatic soft actuators.

Layers, each importing only the ones before it (function-level imports too;
``tests/test_layers.py`` holds the table): :mod:`pneugym.errors`; small utilities (seeds,
resources, outputs, zoo, report); :mod:`pneugym.settings` (the TOML loader, no schema of its
own); :mod:`pneugym.fluid` (the lubrication PDE, Eq. 11/17, long-wave Eq. 20, its implicit
batched stepper, dimensionless form and analytic solutions) and :mod:`pneugym.network`;
:mod:`pneugym.mechanics` (bladder pressure to joint angles, Eq. 19) and :mod:`pneugym.chain`
(the MuJoCo chain); video; :mod:`pneugym.envs` (the Gymnasium tasks and the settings schema);
:mod:`pneugym.control` (baselines, ``make_policy``, the residual wrapper); :mod:`pneugym.sb3`
(model files); training; testing; experiments, fit, bench; :mod:`pneugym.commands` (argparse
lives only here); :mod:`pneugym.cli`.

``import pneugym`` registers the Gymnasium ids of :data:`ENV_IDS` (``PneuGym/BendReach-v0``,
``ValveReach-v0``, ``Track-v0``, ``ArmReach-v0``) with string entry points, so it costs only Gymnasium's registry:
neither numba nor MuJoCo nor :mod:`pneugym.envs` is imported until an env is made. This is
what makes ``gym.make`` work in a worker process (``SubprocVecEnv`` with the forkserver or
spawn start) that only ran ``import pneugym``.
"""

import os as _os

# Headless machines have no display: pick MuJoCo's EGL backend unless told otherwise,
# before anything imports mujoco. A display or an explicit MUJOCO_GL wins.
if not _os.environ.get("DISPLAY") and not _os.environ.get("WAYLAND_DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from pneugym.errors import ParameterError, PneugymError, SolverError  # noqa: E402

__version__ = "0.2.0"

#: Steps per episode of the registered ids: 6 s at the default 0.05 s control period.
DEFAULT_EPISODE_STEPS = 120

#: id -> (entry point, vector entry point), as strings: nothing is imported to register.
ENV_IDS = {
    "PneuGym/BendReach-v0": ("pneugym.envs.reach:BendReachEnv",
                             "pneugym.envs.vector:BendReachVectorEnv"),
    "PneuGym/ValveReach-v0": ("pneugym.envs.reach:ValveReachEnv",
                              "pneugym.envs.vector:ValveReachVectorEnv"),
    # ArmReach's entry points take the deprecated residual_scale (the control layer's wrapper)
    "PneuGym/ArmReach-v0": ("pneugym.control.residual:make_arm_reach",
                            "pneugym.control.residual:make_arm_reach_vector"),
    "PneuGym/Track-v0": ("pneugym.envs.track:TrackEnv", "pneugym.envs.track:TrackVectorEnv"),
    "PneuGym/BendReachUncertain-v0": ("pneugym.envs.reach:BendReachEnv",
                                      "pneugym.envs.vector:BendReachVectorEnv"),
    "PneuGym/Robot-v0": ("pneugym.envs.robot:RobotEnv", "pneugym.envs.robot:RobotVectorEnv"),
}
#: Settings of the ids that are a task with other defaults (docs/uncertain.md): BendReach
#: whose compliance c is unknown, x[0.5, 2] per episode, with no pressure sensor in the
#: actuator (only the supply pressure and flow) and the last 8 frames in the observation.
ENV_KWARGS = {"PneuGym/BendReachUncertain-v0": {"randomize_compliance": (0.5, 2.0),
                                                "observation": "supply", "frame_stack": 8}}
#: Steps per episode of the ids that differ from :data:`DEFAULT_EPISODE_STEPS` (Track: 8 s;
#: Robot: None, its robot file's episode_steps, the env truncates itself).
EPISODE_STEPS = {"PneuGym/Track-v0": 160, "PneuGym/Robot-v0": None}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (idempotent: a second call changes nothing)."""
    from gymnasium.envs.registration import register, registry

    for env_id, (entry, vector_entry) in ENV_IDS.items():
        if env_id not in registry:  # importing twice (or reloading) must not warn
            register(id=env_id, entry_point=entry, vector_entry_point=vector_entry,
                     max_episode_steps=EPISODE_STEPS.get(env_id, DEFAULT_EPISODE_STEPS),
                     kwargs=dict(ENV_KWARGS.get(env_id, {})))


register_envs()

__all__ = ["DEFAULT_EPISODE_STEPS", "ENV_IDS", "ENV_KWARGS", "ParameterError", "PneugymError", "SolverError",
           "__version__", "register_envs"]
