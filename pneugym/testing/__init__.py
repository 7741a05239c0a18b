"""Checkers a user runs on their own simulation objects (like SB3's ``check_env``).

:func:`check_stepper` checks the laws a fluid stepper must keep on every step -- mass
balance, the discrete maximum principle, the pressure floor (docs/model.md C9), gas
consistency, finite values, Newton convergence -- each as a small check with a message
naming its law (:mod:`pneugym.testing.stepper_checks`; docs/stress.md, "Checking your own
stepper"). ``pneugym bench stress`` and ``tests/stress`` run the same checks.
"""

from pneugym.testing.stepper_checks import (
    LAWS,
    GasLedger,
    InvariantError,
    StepCheck,
    StepperSnapshot,
    Violation,
    boundary_pressures,
    check_stepper,
    pressure_range,
)

__all__ = ["LAWS", "GasLedger", "InvariantError", "StepCheck", "StepperSnapshot", "Violation",
           "boundary_pressures", "check_stepper", "pressure_range"]
