"""pneugym.chain.ChainScene: kinematic pose = Eq. 19 chain, dynamic tracking, obstacles, colours."""

import math

import mujoco
import numpy as np
import pytest

from pneugym.chain import Box, ChainConfig, ChainScene, viridis
from pneugym.errors import ParameterError
from pneugym.mechanics import Mechanics

rng = np.random.default_rng(7)


# -- kinematic mode: MuJoCo's chain is the analytic chain of Eq. 19 -----------------------------
@pytest.mark.parametrize("n", [1, 10, 30])
def test_kinematic_tip_equals_analytic_chain_sum_eq19(n):
    length = 0.1 / n
    mech = Mechanics(n, length)
    scene = ChainScene(n_links=n, link_length_m=length)
    for scale in (1e5, 5e5, 3e6):  # up to ~ 3 turns of total bend for 30 links
        p = rng.uniform(-0.2, 1.0, n) * scale
        scene.set_targets(mech.joint_angles(p))
        scene.advance()
        x, y, heading = mech.tip_pose(p)
        np.testing.assert_allclose(scene.tip_position(), [x, y], rtol=0, atol=1e-9)
        assert scene.tip_heading() == pytest.approx(heading, abs=1e-12)
        np.testing.assert_allclose(scene.joint_angles(), mech.joint_angles(p), atol=1e-15)
        np.testing.assert_allclose(scene.link_points(), mech.chain_points(p), atol=1e-9)
        # heading from the tip site's frame agrees modulo 2 pi
        xmat = scene.data.site("tip").xmat.reshape(3, 3)
        wrapped = math.atan2(xmat[2, 0], xmat[0, 0])
        assert math.remainder(wrapped - heading, 2 * math.pi) == pytest.approx(0, abs=1e-9)


def test_kinematic_pose_waits_for_advance_and_time_accumulates():
    scene = ChainScene(n_links=4, link_length_m=0.02)
    scene.set_targets([0.1, 0.2, 0.0, -0.1])
    np.testing.assert_allclose(scene.joint_angles(), 0.0)
    scene.advance(0.05)
    scene.advance(0.05)
    np.testing.assert_allclose(scene.joint_angles(), [0.1, 0.2, 0.0, -0.1])
    assert scene.time_s == pytest.approx(0.1)
    np.testing.assert_allclose(scene.targets, [0.1, 0.2, 0.0, -0.1])


def test_kinematic_mode_ignores_obstacles():
    mech = Mechanics(10, 0.01)
    p = np.full(10, 3e5)
    scene = ChainScene(n_links=10, obstacles=(Box((0.075, 0.02), (0.01, 0.004)),))
    scene.set_targets(mech.joint_angles(p))
    scene.advance(0.5)
    np.testing.assert_allclose(scene.tip_position(), mech.tip_pose(p)[:2], atol=1e-9)


def test_set_pose_and_reset():
    scene = ChainScene(n_links=5, mode="dynamic")
    scene.set_pose(np.full(5, 0.1))
    np.testing.assert_allclose(scene.joint_angles(), 0.1)
    np.testing.assert_allclose(scene.data.qvel, 0.0)
    scene.reset()
    np.testing.assert_allclose(scene.joint_angles(), 0.0)
    assert scene.time_s == 0.0 and np.all(scene.targets == 0.0)


# -- dynamic mode ----------------------------------------------------------------------------
SETTLE_S = 0.4  # measured: 0.08 s (N=1), 0.18-0.21 s (N=10), 0.23 s (N=30) to 1 % of a link


def _step_response(n, pressure_pa, obstacles=()):
    length = 0.1 / n
    mech = Mechanics(n, length)
    p = np.full(n, pressure_pa)
    scene = ChainScene(n_links=n, link_length_m=length, mode="dynamic", obstacles=obstacles)
    scene.set_targets(mech.joint_angles(p))
    target = np.array(mech.tip_pose(p)[:2])
    errors = []
    for _ in range(round(0.6 / 0.02)):
        scene.advance(0.02)
        errors.append(np.linalg.norm(scene.tip_position() - target) / length)
    return scene, np.array(errors), target


@pytest.mark.parametrize("n", [1, 10, 30])
def test_dynamic_settles_to_kinematic_pose_after_pressure_step(n):
    """Step 0 -> 2 bar in every bladder: the tip is within 1 % of a link of the Eq. 19 pose
    after SETTLE_S and stays there (default kp, damping, armature, 2 ms timestep)."""
    scene, errors, target = _step_response(n, 2e5)
    times = 0.02 * np.arange(1, errors.size + 1)
    length = scene.config.link_length_m
    assert np.linalg.norm(target - [n * length, 0.0]) / length > 0.1  # it really had to move
    assert np.all(errors[times >= SETTLE_S - 1e-9] < 0.01), errors
    assert scene.time_s == pytest.approx(0.6)


def test_gravity_sags_the_dynamic_chain_a_little():
    scene = ChainScene(n_links=10, mode="dynamic")
    scene.advance(0.5)
    sag = scene.tip_position()[1]
    assert -0.01 * scene.config.link_length_m < sag < -1e-4 * scene.config.link_length_m


def test_obstacle_in_the_path_stops_the_chain():
    box = Box((0.075, 0.02), (0.01, 0.004))  # above links 7-9 of the straight chain
    free, free_err, target = _step_response(10, 3e5)
    blocked, err, _ = _step_response(10, 3e5, obstacles=(box,))
    assert free_err[-1] < 0.01
    assert err[-1] > 3.0  # the tip stays > 3 link lengths short of its kinematic target
    # and no link centre line gets into the box deeper than a tenth of the link radius
    r = blocked.config.link_radius_m
    pts = blocked.link_points()
    inside_x = (pts[:, 0] > 0.065) & (pts[:, 0] < 0.085)
    assert np.all(pts[inside_x, 1] < 0.016 - 0.9 * r)
    assert blocked.data.ncon > 0


def test_durations_must_be_multiples_of_the_timestep():
    scene = ChainScene(n_links=3, mode="dynamic")
    assert scene.substeps(0.1) == 50 and scene.substeps(0.0) == 0
    with pytest.raises(ParameterError, match="duration_s"):
        scene.advance(0.003)
    with pytest.raises(ParameterError, match="duration_s"):
        scene.advance(-0.002)
    with pytest.raises(ParameterError, match="duration_s"):
        ChainScene(n_links=3).advance(float("nan"))


# -- colours ---------------------------------------------------------------------------------
def test_pressure_colours_follow_the_viridis_scale():
    scene = ChainScene(n_links=5)
    before = scene.link_colors()
    p = np.array([-1e4, 0.0, 1e5, 2e5, 5e5])
    scene.set_pressure_colors(p, p_max=2e5)
    rgba = scene.link_colors()
    assert not np.allclose(rgba, before)
    np.testing.assert_allclose(rgba[:, 3], 1.0)
    np.testing.assert_allclose(rgba[:, :3], viridis([0, 0, 0.5, 1, 1]), atol=1e-6)
    np.testing.assert_allclose(viridis([0.0, 1.0]), [[0.267, 0.0049, 0.3294],
                                                    [0.9932, 0.9062, 0.1439]])
    with pytest.raises(ParameterError, match="p_max"):
        scene.set_pressure_colors(p, p_max=0.0)
    with pytest.raises(ParameterError, match=r"\bp\b"):
        scene.set_pressure_colors([np.nan] * 5, p_max=1e5)
    with pytest.raises(ParameterError, match=r"\bp\b"):
        scene.set_pressure_colors([1.0] * 4, p_max=1e5)


# -- no GL until a frame is asked for ----------------------------------------------------------
def test_no_renderer_until_render(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("a Renderer was created")

    monkeypatch.setattr(mujoco, "Renderer", forbidden)
    scene = ChainScene(n_links=10, mode="dynamic")
    scene.set_targets(np.full(10, 0.05))
    scene.advance(0.1)
    scene.set_pressure_colors(np.full(10, 1e5), 2e5)
    scene.tip_position()
    assert scene._frames is None and not scene.has_renderer
    scene.close()
    scene.close()  # idempotent without a renderer


# -- bad input -------------------------------------------------------------------------------
def test_bad_targets_and_construction():
    scene = ChainScene(n_links=3)
    with pytest.raises(ParameterError, match="joint_angles"):
        scene.set_targets([0.0, np.nan, 0.0])
    with pytest.raises(ParameterError, match="joint_angles"):
        scene.set_targets([0.0, 0.0])
    with pytest.raises(ParameterError, match="n_links"):
        ChainScene()
    with pytest.raises(ParameterError, match="n_links"):
        ChainScene(n_links=0)
    with pytest.raises(ParameterError, match="mode"):
        ChainScene(n_links=3, mode="fast")
    with pytest.raises(ParameterError, match="link_length_m"):
        ChainScene(ChainConfig(n_links=3), link_length_m=-1.0)
