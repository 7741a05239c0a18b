"""MuJoCo side of the actuator: the chain model, its scene, colours and frames.

Offscreen rendering on a headless machine relies on ``MUJOCO_GL=egl``, which
:mod:`pneugym` sets as a default before mujoco is imported.  Nothing here imports
:mod:`pneugym.fluid`.
"""

from pneugym.chain.builder import (
    MODES,
    Box,
    ChainConfig,
    build_model,
    build_spec,
    camera_distance_m,
    default_gains,
    template_path,
)
from pneugym.chain.colormap import pressure_rgb, viridis
from pneugym.chain.scene import ChainScene

__all__ = [
    "MODES",
    "Box",
    "ChainConfig",
    "ChainScene",
    "build_model",
    "build_spec",
    "camera_distance_m",
    "default_gains",
    "pressure_rgb",
    "template_path",
    "viridis",
]
