"""JointCoupling: pneugym channels drive named joints of a user's MJCF (docs/own_mjcf.md)."""

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pneugym.chain.coupling import JointCoupling
from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, FluidStepper
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA, Mechanics

LINK = 0.01


def _chain(name, n, z):
    bodies = "".join(f'<body name="{name}{i}" pos="{0 if i == 0 else LINK} 0 {z if i == 0 else 0}">'
                     f'<joint name="{name}{i}" type="hinge" axis="0 -1 0"/>'
                     f'<geom type="capsule" fromto="0 0 0 {LINK} 0 0" size=".002"/>' for i in range(n))
    return bodies + f'<site name="{name}_tip" pos="{LINK} 0 0"/>' + "</body>" * n


XML = (f"<mujoco><worldbody>{_chain('a', 3, 0.0)}{_chain('b', 4, 0.05)}"
       '<body name="free" pos="0 0 -1"><freejoint/><geom size=".01"/></body></worldbody></mujoco>')
CHANNELS = {0: ["a0", "a1", "a2"], 1: ["b0", "b1", "b2", "b3"]}


def _tip(coupling, name):
    m, d = coupling.model, coupling.data
    base = d.xpos[m.body(f"{name}0").id]
    p = d.site(f"{name}_tip").xpos
    return np.array([p[0] - base[0], p[2] - base[2]])


def test_kinematic_pose_is_eq19_chain_for_each_channel():
    c = JointCoupling(XML, {0: CHANNELS[0]})
    p = np.array([[2e4, 5e4, 9e4]])
    c.set_pressures(p)
    c.advance(0.1)
    np.testing.assert_allclose(c.qpos(), DEFAULT_COMPLIANCE_RAD_PER_PA * p[0], rtol=0, atol=1e-15)
    x, y, _ = Mechanics(3, LINK).tip_pose(p[0])
    np.testing.assert_allclose(_tip(c, "a"), [x, y], atol=1e-12)
    assert c.data.time == pytest.approx(0.1)


def test_two_channels_with_own_compliance_follow_a_stepper(tmp_path):
    path = tmp_path / "robot.xml"
    path.write_text(XML)
    c = JointCoupling(path, {1: CHANNELS[0], 0: ["b0", "b1", "b2"]},
                      compliance_rad_per_pa={0: 1e-6, 1: 2e-6})
    stepper = FluidStepper([BladderActuator(length=0.06, n_bladders=3).grid(),
                            BladderActuator(length=0.03, n_bladders=3).grid()])
    stepper.set_inlet("pressure", pressure=[3e4, 6e4])
    stepper.advance(0.3)
    c.step(stepper, 0.0)
    p = stepper.probe_pressure()
    # the mapping's order: channel 1 (joints a*) first, then channel 0 (joints b0..b2)
    np.testing.assert_allclose(c.qpos(), np.r_[2e-6 * p[1], 1e-6 * p[0]], rtol=1e-14)
    assert c.qpos()[3] > c.qpos()[5] > 0  # the long channel's front is still travelling
    assert c.data.qpos[c.model.joint("b3").qposadr[0]] == 0.0  # an uncoupled joint stays


def test_mismatched_pressures_are_refused():
    c = JointCoupling(XML, CHANNELS)
    with pytest.raises(ParameterError, match="does not fit channel 0"):
        c.set_pressures(np.zeros((2, 4)))
    with pytest.raises(ParameterError, match="does not fit channel 1"):
        c.set_pressures([np.zeros(3)])
    with pytest.raises(ParameterError, match="bladder_p"):
        c.set_pressures(np.zeros(7))
    with pytest.raises(ParameterError, match="bladder_p"):
        c.set_pressures([np.zeros(3), np.full(4, np.nan)])


def test_dynamic_mode_adds_actuators_and_converges_to_the_targets():
    c = JointCoupling(XML, CHANNELS, mode="dynamic", kp_nm_per_rad=0.1)
    assert c.model.nu == 7
    assert mujoco.mj_name2id(c.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "pneugym_ch1_j3") >= 0
    p = [np.full(3, 8e4), np.full(4, 4e4)]  # rows of different lengths: a list
    c.set_pressures(p)
    c.advance(0.0)
    assert np.all(c.qpos() == 0.0)  # no time, no motion
    c.advance(1.0)
    want = DEFAULT_COMPLIANCE_RAD_PER_PA * np.r_[p[0], p[1]]
    np.testing.assert_allclose(c.qpos(), want, atol=0.1 * want.max())  # gravity sags a little
    assert np.all(np.isfinite(c.data.qacc))
    with pytest.raises(ParameterError, match="multiple of the model timestep"):
        c.advance(0.0031)


def test_pressure_colours_reach_the_coupled_bodies_only():
    c = JointCoupling(XML, CHANNELS)
    p = [np.zeros(3), np.full(4, 1e5)]
    before = c.model.geom_rgba.copy()
    c.set_pressure_colors(p, 1e5)
    changed = np.flatnonzero(np.any(c.model.geom_rgba != before, axis=1))
    assert len(changed) == 7  # three a-links (dark), four b-links (yellow), not the free body
    assert c.model.geom_rgba[c.model.geom(c._geoms[3][0]).id, 0] > 0.9


@pytest.mark.parametrize("kwargs,match", [
    ({"channels": {}}, "channels must be a non-empty mapping"),
    ({"channels": {-1: ["a0"]}}, "channel indices"),
    ({"channels": {0: "a0"}}, "non-empty list of joint names"),
    ({"channels": {0: ["a0"], 1: ["a0"]}}, "coupled twice"),
    ({"channels": {0: ["nope"]}}, "no joint 'nope'"),
    ({"channels": {0: ["a0"]}, "mode": "fast"}, "mode"),
    ({"channels": {0: ["a0"]}, "kp_nm_per_rad": 0.0}, "kp_nm_per_rad"),
    ({"channels": {0: ["a0"]}, "compliance_rad_per_pa": {1: 1e-6}}, "no value for channels"),
    ({"channels": {0: ["a0"]}, "compliance_rad_per_pa": -1.0}, "compliance_rad_per_pa"),
])
def test_bad_arguments_raise_parameter_errors(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        JointCoupling(XML, **kwargs)


def test_free_joint_and_bad_mjcf_are_refused(tmp_path):
    xml = XML.replace("<freejoint/>", '<freejoint name="f"/>')
    with pytest.raises(ParameterError, match="hinge or a slide"):
        JointCoupling(xml, {0: ["f"]})
    with pytest.raises(ParameterError, match="no file"):
        JointCoupling(str(tmp_path / "missing.xml"), {0: ["a0"]})
    with pytest.raises(ParameterError, match="could not parse"):
        JointCoupling("<mujoco><worldbody>", {0: ["a0"]})
    with pytest.raises(ParameterError, match="mjcf must be"):
        JointCoupling(42, {0: ["a0"]})


def test_the_documented_example_runs(capsys):
    doc = (Path(__file__).resolve().parents[2] / "docs" / "own_mjcf.md").read_text()
    code = re.search(r"```python\n(.*?)```", doc, re.S).group(1)
    exec(compile(code, "docs/own_mjcf.md", "exec"), {})
    out = capsys.readouterr().out
    numbers = [float(v) for v in re.findall(r"-?\d+\.\d+", out)]
    assert len(numbers) == 6 and out.strip().endswith(" 5")
    short, long_ = numbers[:3], numbers[3:]
    assert min(short) > max(long_[1:]) > 0  # the long finger lags
