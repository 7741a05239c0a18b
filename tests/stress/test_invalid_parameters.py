"""Invalid parameters are rejected when they are given, with a ParameterError naming them.

Zero / negative / non-finite geometry, modulus, viscosity and atmosphere; boundary and
initial pressures at or below max(-p_atm, -E w / r) (ERRATA 9: a clear error); bad time
steps and tolerances. (Known gaps are in test_known_bugs.py: bugs 4-7 and 9.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from _stress_strategies import stress_settings
from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, FluidStepper, Gas, SegmentedChannel

BAD_POSITIVE = [0.0, -1.0, -1e-300, math.nan, math.inf, -math.inf]

ACTUATOR = {"length": "length", "r_channel": "channel radius", "r_bladder": "bladder radius",
            "w_channel": "channel wall", "w_bladder": "bladder wall",
            "youngs": "Young's modulus"}
TUBE = {"length": "length", "radius": "radius", "wall": "wall", "youngs": "Young's modulus"}
GAS = {"viscosity": "viscosity", "p_atm": "p_atm", "temperature": "temperature",
       "specific_gas_constant": "specific_gas_constant"}


@pytest.mark.parametrize("value", BAD_POSITIVE)
@pytest.mark.parametrize("field", sorted(ACTUATOR))
def test_actuator_rejects_non_positive_or_non_finite(field, value):
    with pytest.raises(ParameterError, match=ACTUATOR[field]):
        BladderActuator(**{field: value})


@pytest.mark.parametrize("value", BAD_POSITIVE)
@pytest.mark.parametrize("field", sorted(TUBE))
def test_uniform_channel_rejects_non_positive_or_non_finite(field, value):
    args = dict(length=0.1, radius=50e-6, wall=5e-6, youngs=1e7, cells=10)
    with pytest.raises(ParameterError, match=TUBE[field]):
        SegmentedChannel.uniform(**{**args, field: value})


@pytest.mark.parametrize("value", BAD_POSITIVE)
@pytest.mark.parametrize("field", sorted(GAS))
def test_gas_rejects_non_positive_or_non_finite(field, value):
    with pytest.raises(ParameterError, match=GAS[field]):
        Gas(**{field: value})


@pytest.mark.parametrize("kwargs, name", [
    ({"n_bladders": 0}, "n_bladders"), ({"n_bladders": 2.5}, "n_bladders"),
    ({"channel_fraction": 0.0}, "channel_fraction"), ({"channel_fraction": 1.0}, "channel_fraction"),
])
def test_actuator_rejects_bad_counts_and_fractions(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        BladderActuator(**kwargs)


@pytest.mark.parametrize("kwargs, name", [
    ({"cells_per_channel": 0}, "cells_per_channel"), ({"cells_per_bladder": 0}, "cells_per_bladder"),
    ({"model": "longwave", "longwave_cells": 1}, "longwave_cells"), ({"model": "fem"}, "model"),
])
def test_grid_rejects_bad_resolution(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        BladderActuator().grid(**kwargs)


@pytest.mark.parametrize("kwargs, name", [
    ({"rtol": 0.0}, "rtol"), ({"rtol": math.nan}, "rtol"), ({"rtol": 2.0}, "rtol"),
    ({"atol": 0.0}, "atol"), ({"atol": -1.0}, "atol"), ({"fixed_step": 0.0}, "fixed_step"),
    ({"max_principle_slack": 0.0}, "max_principle_slack"), ({"backend": "gpu"}, "backend"),
])
def test_stepper_rejects_bad_settings(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        FluidStepper(BladderActuator().grid(), **kwargs)


def _floor(act: BladderActuator, gas: Gas) -> float:
    return max(-gas.p_atm, act.collapse_pressure())


# Fig. 4 bladders collapse at -0.5 bar (ERRATA 9); a 0.3 bar atmosphere floors at -0.3 bar.
CONFIGS = [(BladderActuator(), Gas()), (BladderActuator(), Gas(p_atm=3e4)),
           (BladderActuator(youngs=1e9), Gas())]


@pytest.mark.parametrize("act, gas", CONFIGS)
@pytest.mark.parametrize("below", [0.0, 1e-6, 0.5, 10.0])   # at the floor, and beneath it
def test_boundary_pressure_at_or_below_the_floor_is_rejected(act, gas, below):
    floor = _floor(act, gas)
    p = floor - below * abs(floor)
    st = FluidStepper(act.grid(), gas)
    with pytest.raises(ParameterError, match="inlet pressure"):
        st.set_inlet("pressure", pressure=p)
    with pytest.raises(ParameterError, match="inlet pressure"):
        st.set_inlet("valve", pressure=p)
    st.set_inlet("pressure", pressure=0.0)
    with pytest.raises(ParameterError, match="inlet pressure"):
        st.advance(0.1, inlet_pressure_end=p)
    with pytest.raises(ParameterError, match="pressure"):
        st.set_outlet("pressure", pressure=p)
    with pytest.raises(ParameterError, match="initial_pressure"):
        FluidStepper(act.grid(), gas, initial_pressure=p)


@pytest.mark.parametrize("act, gas", CONFIGS)
def test_boundary_pressure_just_above_the_floor_is_accepted(act, gas):
    p = _floor(act, gas) * (1 - 1e-6)
    st = FluidStepper(act.grid("longwave"), gas)
    st.set_inlet("pressure", pressure=p)
    st.advance(0.01)
    st.set_outlet("pressure", pressure=p)
    FluidStepper(act.grid("longwave"), gas, initial_pressure=p)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_boundary_values_are_rejected(value):
    st = FluidStepper(BladderActuator().grid())
    for call in (lambda: st.set_inlet("pressure", pressure=value),
                 lambda: st.set_inlet("valve", pressure=value),
                 lambda: st.set_inlet("valve", pressure=0.0, conductance=value),
                 lambda: st.set_outlet("pressure", pressure=value),
                 lambda: st.advance(value),
                 lambda: st.advance(0.1, inlet_pressure_end=value)):
        with pytest.raises(ParameterError):
            call()
    with pytest.raises(ParameterError, match="initial_pressure"):
        FluidStepper(BladderActuator().grid(), initial_pressure=np.r_[np.zeros(49), value])


@pytest.mark.parametrize("dt", [0.0, -1.0, "one"])
def test_bad_time_step_is_rejected(dt):
    st = FluidStepper(BladderActuator().grid())
    with pytest.raises(ParameterError, match="dt"):
        st.advance(dt)


def test_negative_valve_conductance_is_rejected():
    st = FluidStepper(BladderActuator().grid())
    with pytest.raises(ParameterError, match="conductance"):
        st.set_inlet("valve", pressure=1e5, conductance=-1e-12)


@pytest.mark.parametrize("channels", [None, [0]])
def test_non_numeric_inlet_settings_name_the_parameter_and_change_nothing(channels):
    st = FluidStepper(BladderActuator().grid())
    st.set_inlet("pressure", pressure=1e4)
    with pytest.raises(ParameterError, match="conductance"):
        st.set_inlet("valve", pressure=2e4, conductance="wide", channels=channels)
    with pytest.raises(ParameterError, match="inlet pressure"):
        st.set_inlet("pressure", pressure="high", channels=channels)
    if channels is None:  # the one-setting path checks everything before it sets anything
        assert st.inlet_pressure()[0] == 1e4


@stress_settings(max_examples=60)
@given(pi_E=st.floats(1e-2, 1e4), pi_P=st.floats(1e-2, 1e3), p_in=st.floats(1e3, 1e6),
       frac=st.floats(1e-6, 10.0))
def test_floor_check_over_the_parameter_space(pi_E, pi_P, p_in, frac):
    """Everywhere in the issue-8 space: at/below the floor rejected, just above accepted."""
    act = BladderActuator(youngs=pi_E * p_in * 1e-3 / 5e-6)   # Π_E of the bladder
    gas = Gas(p_atm=pi_P * p_in)
    floor = _floor(act, gas)
    st = FluidStepper(act.grid("longwave", longwave_cells=4), gas)
    with pytest.raises(ParameterError, match="inlet pressure"):
        st.set_inlet("pressure", pressure=floor - frac * abs(floor) * 1e-3)
    st.set_inlet("pressure", pressure=floor * (1 - 1e-6))
