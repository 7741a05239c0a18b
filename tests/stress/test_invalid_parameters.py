"""Invalid parameters are rejected when they are given, with a ParameterError naming them.

Zero / negative / non-finite geometry, modulus, viscosity and atmosphere; boundary and
initial pressures at or below max(-p_atm, -E w / r) (docs/model.md C9: a clear error); bad time
steps and tolerances. (Known gaps are in test_known_bugs.py: bugs 4-7 and 9.)
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from _stress_strategies import stress_settings
from hypothesis import given
from hypothesis import strategies as st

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


# Fig. 4 bladders collapse at -0.5 bar (docs/model.md C9); a 0.3 bar atmosphere floors at -0.3 bar.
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
    """Everywhere in the stress space: at/below the floor rejected, just above accepted."""
    act = BladderActuator(youngs=pi_E * p_in * 1e-3 / 5e-6)   # Π_E of the bladder
    gas = Gas(p_atm=pi_P * p_in)
    floor = _floor(act, gas)
    st = FluidStepper(act.grid("longwave", longwave_cells=4), gas)
    with pytest.raises(ParameterError, match="inlet pressure"):
        st.set_inlet("pressure", pressure=floor - frac * abs(floor) * 1e-3)
    st.set_inlet("pressure", pressure=floor * (1 - 1e-6))


# --- hostile inputs (items 2, 6, 7, 9, 10) ------------------------------------
# Each raised something other than a ParameterError naming the parameter (a numba
# TypingError, a TypeError or IndexError from numpy, a segfault), or was silently
# accepted ('1e5' as 10^5 s, True as 1, a complex number without its imaginary part, a
# pressure that makes the gas content inf). The contract: every public fluid structure is
# validated once, where it is made, and a bad input raises ParameterError naming it.

from pneugym.fluid import Grid, Segment  # noqa: E402
from pneugym.fluid.laws import CellLaws, UserLaws  # noqa: E402

_LW = BladderActuator().grid("longwave")


def _stepper(**kwargs):
    return FluidStepper(_LW, **kwargs)


def _tubes(n=20):
    return CellLaws.single_tube(np.full(n, 50e-6), 5e-6, 1e7)


def _grid(widths=None, laws=None, same=None, *probes):
    widths = np.full(20, 1e-3) if widths is None else widths
    return Grid(widths, _tubes() if laws is None else laws, np.ones(19, bool) if same is None else same,
                *probes)


def _zero_cell_grid_advanced():
    st = FluidStepper(Grid(np.zeros(0), CellLaws.single_tube(np.zeros(0), 5e-6, 1e7), np.ones(0, bool)))
    st.set_inlet("pressure", 1e5)
    st.advance(0.05)


def _user_laws(area):
    return UserLaws(_LW.centres, area, lambda x, p: 1e-18 + 0 * p)


HOSTILE = {
    # shapes, lengths and dtypes that reach compiled code (item 2)
    "0-cell grid (segfaulted)": (_zero_cell_grid_advanced, "cells"),
    "same_law shorter than the faces": (lambda: _grid(same=np.ones(0, bool)), "same_law"),
    "same_law of floats": (lambda: _grid(same=np.full(19, 0.5)), "same_law"),
    "2-D widths": (lambda: _grid(widths=np.full((20, 1), 1e-3)), "widths"),
    "NaN width": (lambda: _grid(widths=np.r_[np.full(19, 1e-3), np.nan]), "widths"),
    "negative width": (lambda: _grid(widths=np.r_[np.full(19, 1e-3), -1.0]), "widths"),
    "laws for another cell count": (lambda: _grid(laws=_tubes(10)), "laws"),
    "laws None": (lambda: Grid(np.full(20, 1e-3), None, np.ones(19, bool)), "laws"),
    "probe index past the last cell": (
        lambda: _grid(None, None, None, None, np.zeros(1), np.array([99]), np.zeros(1)), "probe_left"),
    "CellLaws tables of two shapes": (
        lambda: CellLaws(np.ones((3, 1)), np.ones((3, 2)), np.ones((3, 1)), np.ones((3, 1))), "area_comp"),
    "CellLaws 1-D tables": (lambda: CellLaws(*[np.ones(3)] * 4), "area_coef"),
    "CellLaws with no area": (
        lambda: CellLaws(np.zeros((3, 1)), np.ones((3, 1)), np.ones((3, 1)), np.ones((3, 1))), "area_coef"),
    "CellLaws negative compliance": (
        lambda: CellLaws(np.ones((3, 1)), -np.ones((3, 1)), np.ones((3, 1)), np.ones((3, 1))), "area_comp"),
    "single_tube of mismatched lengths": (
        lambda: CellLaws.single_tube(np.full(3, 1e-4), np.full(2, 5e-6), 1e7), "tube radius"),
    "user law of the wrong shape": (lambda: _user_laws(lambda x, p: np.ones(3)), "user law"),
    "user law returning a string": (lambda: _user_laws(lambda x, p: "big"), "user law"),
    "user law not callable": (lambda: UserLaws(_LW.centres, 1.0, 2.0), "area_fn"),
    # stepper arguments (item 10)
    "FluidStepper(None)": (lambda: FluidStepper(None), "grids"),
    "grids of strings": (lambda: FluidStepper(["grid"]), "grids"),
    "gas None": (lambda: FluidStepper(_LW, None), "gas"),
    "a string among the gases": (lambda: FluidStepper([_LW, _LW], [Gas(), "air"]), "gas"),
    "initial_pressure 'abc'": (lambda: _stepper(initial_pressure="abc"), "initial_pressure"),
    "initial_pressure '1e5'": (lambda: _stepper(initial_pressure="1e5"), "initial_pressure"),
    "initial_pressure True": (lambda: _stepper(initial_pressure=True), "initial_pressure"),
    "complex initial_pressure": (lambda: _stepper(initial_pressure=np.array([1e4 + 1j])), "initial_pressure"),
    "rtol '1e-4'": (lambda: _stepper(rtol="1e-4"), "rtol"),
    "rtol True": (lambda: _stepper(rtol=True), "rtol"),
    "fixed_step [1e-3]": (lambda: _stepper(fixed_step=[1e-3]), "fixed_step"),
    "rest_tolerance '0.1'": (lambda: _stepper(rest_tolerance="0.1"), "rest_tolerance"),
    "backend as an array": (lambda: _stepper(backend=np.array(["numba", "x"])), "backend"),
    "advance([0.05])": (lambda: _stepper().advance([0.05]), "dt"),
    "advance('1e5')": (lambda: _stepper().advance("1e5"), "dt"),
    "advance(True)": (lambda: _stepper().advance(True), "dt"),
    "inlet_pressure_end '1e4'": (lambda: _stepper().advance(0.1, inlet_pressure_end="1e4"),
                                 "inlet_pressure_end"),
    "set_inlet(None, 1e5)": (lambda: _stepper().set_inlet(None, 1e5), "inlet kind"),
    "set_inlet(3, 1e5)": (lambda: _stepper().set_inlet(3, 1e5), "inlet kind"),
    "inlet pressure '1e5'": (lambda: _stepper().set_inlet("pressure", "1e5"), "inlet pressure"),
    "inlet pressure True": (lambda: _stepper().set_inlet("pressure", True), "inlet pressure"),
    "complex inlet pressures": (lambda: _stepper().set_inlet("pressure", np.array([1e5 + 2j])),
                                "inlet pressure"),
    "numpy complex dt": (lambda: _stepper().advance(np.complex128(0.1)), "dt"),
    "inlet pressure ['1e5']": (lambda: _stepper().set_inlet("pressure", ["1e5"]), "inlet pressure"),
    "channels True": (lambda: _stepper().set_inlet("pressure", 1e5, channels=True), "channels"),
    "ragged channels": (lambda: _stepper().set_inlet("pressure", 1e5, channels=[[0], [0, 1]]), "channels"),
    "conductance '1e-12'": (lambda: _stepper().set_inlet("valve", 1e5, conductance="1e-12"), "conductance"),
    "conductance True": (lambda: _stepper().set_inlet("valve", 1e5, conductance=True), "conductance"),
    "outlet pressure True": (lambda: _stepper().set_outlet("pressure", True), "outlet pressure"),
    "outlet pressure '0'": (lambda: _stepper().set_outlet("pressure", "0"), "outlet pressure"),
    # upper bounds: no inf mass (item 7)
    "initial_pressure 1e300": (lambda: _stepper(initial_pressure=1e300), "MAX_GAUGE_PRESSURE_PA"),
    "inlet pressure 1e300": (lambda: _stepper().set_inlet("pressure", 1e300), "MAX_GAUGE_PRESSURE_PA"),
    "inlet pressures [1e300]": (lambda: _stepper().set_inlet("pressure", np.array([1e300])),
                                "MAX_GAUGE_PRESSURE_PA"),
    "valve supply 1e300": (lambda: _stepper().set_inlet("valve", 1e300), "MAX_GAUGE_PRESSURE_PA"),
    "outlet pressure 1e300": (lambda: _stepper().set_outlet("pressure", 1e300), "MAX_GAUGE_PRESSURE_PA"),
    "ramp to 1e300": (lambda: _stepper().advance(0.1, inlet_pressure_end=1e300), "MAX_GAUGE_PRESSURE_PA"),
    "Gas R T = 1e-600": (lambda: Gas(temperature=1e-300, specific_gas_constant=1e-300), "specific_gas_constant"),
    "Gas p_atm 1e300": (lambda: Gas(p_atm=1e300), "p_atm"),
    "tube modulus 1e-300": (lambda: BladderActuator(youngs=1e-300), "Young's modulus"),
    "bladder radius 1e300": (lambda: BladderActuator(r_bladder=1e300), "bladder radius"),
    # checked but not converted (item 9)
    "Gas(viscosity='1.85e-5')": (lambda: Gas(viscosity="1.85e-5"), "viscosity"),
    "Gas(p_atm=True)": (lambda: Gas(p_atm=True), "p_atm"),
    "Gas(temperature=numpy complex)": (lambda: Gas(temperature=np.complex128(300)), "temperature"),
    "Gas(viscosity=[1e-5])": (lambda: Gas(viscosity=[1e-5]), "viscosity"),
    "BladderActuator(length='0.1')": (lambda: BladderActuator(length="0.1").grid(), "length"),
    "BladderActuator(youngs=True)": (lambda: BladderActuator(youngs=True), "Young's modulus"),
    "BladderActuator(youngs=[1e7])": (lambda: BladderActuator(youngs=[1e7]), "Young's modulus"),
    "Segment(length='0.1')": (lambda: Segment("0.1", 1e-4, 5e-6, 1e7), "segment length"),
    "segments not Segments": (lambda: SegmentedChannel((1, 2)), "segments"),
    "segments None": (lambda: SegmentedChannel(None), "segments"),
    "profile of the wrong length": (lambda: SegmentedChannel.from_profile(
        0.1, lambda x: np.full(3, 1e-4), lambda x: 5e-6, 1e7, 10), "radius"),
    "profile not callable": (lambda: SegmentedChannel.from_profile(0.1, 1e-4, 5e-6, 1e7, 10), "radius"),
    "probe at '0.05'": (lambda: _LW.with_probes("0.05"), "probe position"),
    "probes as a 2-D array": (lambda: _LW.with_probes(np.full((2, 2), 0.05)), "probe position"),
    "long-wave laws of 0 cells": (lambda: BladderActuator().longwave_laws(0), "longwave_cells"),
}

# Huge sizes: refused with the limit in the message, before anything is allocated.
HUGE = {
    "cells_per_channel=1e300": (lambda: BladderActuator().grid(cells_per_channel=1e300), "1000000"),
    "10^4 bladders x 5001 cells": (lambda: BladderActuator(n_bladders=10_000).grid(cells_per_channel=5000),
                                   "MAX_CELLS"),
    "longwave_cells=1e9": (lambda: BladderActuator().grid("longwave", longwave_cells=10**9), "MAX_CELLS"),
    "a Grid of 1e8 cells": (lambda: Grid(np.broadcast_to(1e-3, (10**8,)), _tubes(1), np.ones(1, bool)),
                            "MAX_CELLS"),
    "Segment of 1e9 cells": (lambda: Segment(0.1, 1e-4, 5e-6, 1e7, 10**9), "MAX_CELLS"),
    "two segments of 6e5 cells": (lambda: SegmentedChannel(
        (Segment(0.1, 1e-4, 5e-6, 1e7, 600_000),) * 2), "MAX_CELLS"),
    "profile of 1e9 cells": (lambda: SegmentedChannel.from_profile(
        0.1, lambda x: 1e-4, lambda x: 5e-6, 1e7, 10**9), "MAX_CELLS"),
    "a batch of 3e5 channels": (lambda: FluidStepper([_LW] * 300_000), "MAX_BATCH_CELLS"),
}


@pytest.mark.parametrize("call, name", list(HOSTILE.values()), ids=list(HOSTILE))
def test_hostile_input_raises_a_parameter_error_naming_it(call, name):
    with pytest.raises(ParameterError, match=re.escape(name)):
        call()


@pytest.mark.parametrize("call, limit", list(HUGE.values()), ids=list(HUGE))
def test_huge_sizes_are_refused_naming_the_limit(call, limit):
    with pytest.raises(ParameterError, match=limit):
        call()
