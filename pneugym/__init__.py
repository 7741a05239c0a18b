"""pneugym: viscous-compressible gas flow in miniaturized pneumatic soft actuators.

Layers (each imports only the ones above it):

* :mod:`pneugym.fluid` -- the lubrication PDE (paper Eq. 11/17, long-wave Eq. 20), its
  implicit batched stepper, dimensionless form and analytic solutions;
* :mod:`pneugym.mechanics` -- bladder pressure to joint angles (Eq. 19) and tip pose;
* :mod:`pneugym.chain` -- the MuJoCo chain of links and its offscreen renderer;
* :mod:`pneugym.envs` -- the Gymnasium tasks (registered on import of ``pneugym.envs``).
"""

import os as _os

# Headless machines have no display: pick MuJoCo's EGL backend unless told otherwise,
# before anything imports mujoco. A display or an explicit MUJOCO_GL wins.
if not _os.environ.get("DISPLAY") and not _os.environ.get("WAYLAND_DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from pneugym.errors import ParameterError, PneugymError, SolverError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["ParameterError", "PneugymError", "SolverError", "__version__"]
