"""The input contract of the fluid layer (docs/inputs.md).

Every public structure is validated once, where it is made, and stores the converted
values: what the compiled kernel later reads is C-contiguous, of its dtype and shape, and
finite. The check_* helpers refuse strings, bools and complex numbers wherever a number is
expected, and sequences where one number is (``scalar=True``). Pressures are bounded by
MAX_GAUGE_PRESSURE_PA so the gas content stays finite. (The hostile-input table is in
tests/stress/test_invalid_parameters.py.)
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from pneugym.errors import ParameterError, check_finite, check_int, check_nonnegative, check_positive, check_range
from pneugym.fluid import BladderActuator, FluidStepper, Gas, Grid, Segment
from pneugym.fluid.dimensionless import porous_medium_limit
from pneugym.fluid.laws import MAX_GAUGE_PRESSURE_PA, RADIUS_RANGE_M, WALL_RANGE_M, YOUNGS_RANGE_PA, CellLaws

CHECKS = [check_finite, check_positive, check_nonnegative, check_range]


@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("value", ["1e5", b"1", True, np.bool_(False), 1 + 0j, np.complex128(2.0),
                                   np.array([1.0, 2.0 + 1j]), np.array([True, False]), ["1", 2.0],
                                   [1.0, None]], ids=repr)
def test_checks_refuse_strings_bools_and_complex_numbers(check, value):
    """'1e5' is not 10^5, True is not 1, a complex number does not lose its imaginary part."""
    with pytest.raises(ParameterError, match="the_param must be a real number"):
        check("the_param", value)


@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
def test_checks_convert_what_they_accept(check):
    """Ints, numpy scalars and Fractions come back as float; sequences as float arrays
    unless scalar=True, which refuses them naming the parameter."""
    for value in (3, np.int64(3), np.float32(3.0), Fraction(3, 1)):
        out = check("x", value)
        assert type(out) is float and out == 3.0
    arr = check("x", [1, 2])
    assert isinstance(arr, np.ndarray) and arr.dtype == np.float64
    assert type(check("x", [2.0][0], scalar=True)) is float
    with pytest.raises(ParameterError, match="x must be a single number"):
        check("x", [2.0], scalar=True)


def test_check_int_refuses_bools_and_strings_but_takes_integral_floats():
    assert check_int("n", 4.0) == 4 and type(check_int("n", np.int32(4))) is int
    for bad in (True, np.bool_(True), "4", 4.5, [4]):
        with pytest.raises(ParameterError, match="n must be an integer"):
            check_int("n", bad)


def test_dataclasses_store_the_converted_values():
    """Item 9: what passed the check is what is stored (so it cannot fail later in numba)."""
    gas = Gas(viscosity=np.float32(1.85e-5), p_atm=100_000, temperature=Fraction(293))
    assert all(type(getattr(gas, f)) is float for f in ("viscosity", "p_atm", "temperature"))
    act = BladderActuator(length=1, n_bladders=10.0, youngs=np.int64(10**7))
    assert type(act.length) is float and type(act.n_bladders) is int and type(act.youngs) is float
    seg = Segment(1, 1e-4, 5e-6, 10**7, np.int64(3))
    assert type(seg.length) is float and type(seg.cells) is int


def test_grid_stores_contiguous_arrays_of_the_kernels_dtypes():
    """A Grid built from lists and strided views holds what the kernel reads unchecked."""
    widths = np.full((40, 2), 1e-3)[:, 0]  # a strided view
    g = Grid(list(widths), CellLaws.single_tube(np.full(40, 5e-5), 5e-6, 1e7), [1] * 39, list(range(40)))
    assert g.widths.dtype == np.float64 and g.widths.flags.c_contiguous
    assert g.same_law.dtype == np.bool_ and g.segment.dtype == np.int64
    st = FluidStepper(g)
    st.set_inlet("pressure", 1e4)
    st.advance(0.01)
    assert np.all(np.isfinite(st.p))


def test_a_one_cell_grid_still_advances():
    """The smallest grid allowed (one cell, no inner face) runs through the kernel."""
    g = Grid(np.array([0.01]), CellLaws.single_tube(1e-3, 5e-6, 1e7), np.zeros(0, bool))
    st = FluidStepper(g)
    st.set_inlet("pressure", 1e4)
    st.advance(1.0)
    assert st.p[0, 0] == pytest.approx(1e4, rel=1e-3)


def test_an_empty_channel_selection_changes_nothing():
    st = FluidStepper([BladderActuator().grid("longwave")] * 2)
    st.set_inlet("pressure", 1e4)
    st.set_inlet("pressure", 2e4, channels=[])
    st.set_outlet("pressure", 3e4, channels=[])
    np.testing.assert_array_equal(st.inlet_pressure(), 1e4)
    assert list(st.out_kind) == [st.out_kind[0]] * 2


def test_mass_stays_finite_at_every_accepted_extreme():
    """Item 7: at MAX_GAUGE_PRESSURE_PA in the softest accepted tube (largest radius,
    thinnest wall, lowest modulus) and the extreme accepted gas, mass and mass in kg are
    finite; just above the bound the pressure is refused naming it."""
    r, w, e = RADIUS_RANGE_M[1], WALL_RANGE_M[0], YOUNGS_RANGE_PA[0]
    g = Grid(np.full(4, 1e3), CellLaws.single_tube(np.full(4, r), w, e), np.ones(3, bool))
    gas = Gas(p_atm=1e10, specific_gas_constant=1.0, temperature=1.0, viscosity=1e-7)
    st = FluidStepper(g, gas, initial_pressure=MAX_GAUGE_PRESSURE_PA)
    assert np.all(np.isfinite(st.mass())) and np.all(np.isfinite(st.mass_kg()))
    assert np.all(np.isfinite(st.mass_balance_error()))
    above = MAX_GAUGE_PRESSURE_PA * (1 + 1e-12)
    for call in (lambda: FluidStepper(g, gas, initial_pressure=above),
                 lambda: st.set_inlet("pressure", above), lambda: st.set_inlet("valve", [above]),
                 lambda: st.set_outlet("pressure", above), lambda: st.advance(1.0, inlet_pressure_end=above)):
        with pytest.raises(ParameterError, match="MAX_GAUGE_PRESSURE_PA"):
            call()


def test_pi_groups_of_the_porous_medium_limit_are_single_numbers():
    with pytest.raises(ParameterError, match="pi_E must be a single number"):
        porous_medium_limit("linearized", pi_E=[1.0, 2.0], pi_P=1.0)
