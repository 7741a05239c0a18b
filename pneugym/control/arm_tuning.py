"""ArmReach's ``pid_ik`` in the tuning protocol (:mod:`pneugym.control.tuning`).

``pid_ik`` is :class:`~pneugym.control.arm.ArmPID` with ``inverse="ik"``: per segment, the
feed-forward u*_k (the inverse kinematics of the target's position, nominal c: what the
agent also sees) plus PI(D) on the segment's bend, one gain set for every segment,
conditional integration always on. Its space: Kp, Ki and Kd with the protocol's bounds
(:data:`pneugym.control.tuning.BOUNDS`: Kp in [0, 30], Ki in [0, 200] /s, Kd in [0, 1] s),
searched from the shipped :data:`~pneugym.control.arm.ARM_IK_GAINS` like every other space.

The residual agents (``ArmReach(residual_scale=s)``) add their action to a base that stays
at the gains they were trained with (:data:`~pneugym.control.arm.RESIDUAL_BASE_GAINS`):
re-tuning ``pid_ik`` does not move their environment.
"""

from __future__ import annotations

#: The parameters of ``pid_ik``'s space, in the protocol's order.
NAMES = ("kp", "ki", "kd")


def arm_space(env):
    """The :class:`~pneugym.control.tuning.Space` of ``pid_ik`` on an ArmReach ``env``."""
    from pneugym.control.arm import ARM_IK_GAINS, arm_core
    from pneugym.control.tuning import Space

    arm_core(env)  # ParameterError unless a pressure-commanded ArmReach
    return Space("pid_ik", NAMES, tuple(ARM_IK_GAINS))


def build_arm(env, values: dict):
    """``pid_ik`` with parameter ``values`` ({name: value})."""
    from pneugym.control.arm import ArmPID

    return ArmPID(env, tuple(values[n] for n in NAMES), inverse="ik")
