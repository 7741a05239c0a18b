"""pneugym.chain.builder: the MJCF template, the MjSpec chain, names and object counts."""

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

import pneugym
from pneugym.chain import (
    Box,
    ChainConfig,
    build_model,
    build_spec,
    camera_distance_m,
    default_gains,
    template_path,
)
from pneugym.chain.builder import CAMERA_FOVY_DEG, CAMERA_MARGIN
from pneugym.errors import ParameterError


def test_template_is_shipped_inside_the_package():
    """Inside the package (a wheel installs it), and the clone's models/ is the same folder."""
    path = template_path()
    assert path.name == "chain.xml"
    assert path.parent == Path(pneugym.__file__).resolve().parent / "data" / "models"
    assert path.is_file() and (Path(pneugym.__file__).resolve().parent.parent / "models").resolve() == path.parent
    text = path.read_text()
    assert 'shadowsize="1024"' in text and 'offsamples="0"' in text and "<visual>" in text


# Pinned counts: bodies = world + base + N links; geoms = ground + backdrop + mount + N (+ boxes).
@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
@pytest.mark.parametrize("n", [1, 10, 30])
def test_object_counts(n, mode):
    m = build_model(ChainConfig(n_links=n, link_length_m=0.1 / n, mode=mode))
    assert (m.nbody, m.njnt, m.nu, m.nsite, m.ngeom, m.ncam) == (
        n + 2, n, n if mode == "dynamic" else 0, 1, n + 3, 2)
    assert m.nq == m.nv == n


def test_obstacles_add_one_geom_each():
    boxes = (Box((0.05, 0.03), (0.01, 0.005)), Box((-0.02, -0.05), (0.01, 0.01)))
    m = build_model(ChainConfig(n_links=10, obstacles=boxes))
    assert m.ngeom == 13 + 2
    g = m.geom("obstacle0")
    base = m.body("base").pos
    np.testing.assert_allclose(g.pos, base + [0.05, 0.0, 0.03])
    assert g.size[0] == pytest.approx(0.01) and g.size[2] == pytest.approx(0.005)
    assert g.conaffinity[0] == 1


def test_named_links_joints_geoms_and_tip():
    n, length = 10, 0.012
    cfg = ChainConfig(n_links=n, link_length_m=length, mode="dynamic")
    m = build_model(cfg)
    for i in range(n):
        j = m.joint(f"joint{i}")
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(j.axis, [0, -1, 0])  # normal to the x-z bending plane
        assert j.bodyid[0] == m.body(f"link{i}").id
        g = m.geom(f"bladder{i}")
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert g.size[0] == pytest.approx(cfg.link_radius_m)
        assert g.contype[0] == 1 and g.conaffinity[0] == 0  # links never touch each other
        assert m.actuator(f"act{i}").trnid[0] == j.id
        assert m.actuator(f"act{i}").gainprm[0] == pytest.approx(cfg.kp_nm_per_rad)
        if i:
            np.testing.assert_allclose(m.body(f"link{i}").pos, [length, 0, 0])
    assert m.site("tip").bodyid[0] == m.body(f"link{n - 1}").id
    np.testing.assert_allclose(m.site("tip").pos, [length, 0, 0])
    assert m.body("link0").parentid[0] == m.body("base").id
    assert m.body_mass[m.body("link0").id] == pytest.approx(cfg.link_mass_kg)


def test_template_scales_with_chain_length():
    small = build_model(ChainConfig(n_links=10, link_length_m=0.01))
    big = build_model(ChainConfig(n_links=10, link_length_m=0.1))
    assert big.body("base").pos[2] == pytest.approx(10 * small.body("base").pos[2])
    assert big.geom("backdrop").size[0] == pytest.approx(10 * small.geom("backdrop").size[0])


def test_side_camera_frames_the_reach_disc():
    """Every pose lies within L of the base; 'side' sees +-1.1 L about it, vertically."""
    length = 0.1
    m = build_model(ChainConfig(n_links=10, link_length_m=length / 10))
    cam, base = m.camera("side"), m.body("base").pos
    d = base[1] - cam.pos[1]
    assert cam.pos[0] == pytest.approx(base[0]) and cam.pos[2] == pytest.approx(base[2])
    assert d * math.tan(math.radians(CAMERA_FOVY_DEG) / 2) == pytest.approx(CAMERA_MARGIN * length)
    assert camera_distance_m(CAMERA_MARGIN * length) == pytest.approx(d)
    # Looks along +y with image-up +z: camera x axis = world x, camera -z axis = world +y.
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, cam.quat)
    mat = mat.reshape(3, 3)
    np.testing.assert_allclose(mat[:, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(-mat[:, 2], [0, 1, 0], atol=1e-12)


def test_default_gains_follow_their_rule():
    kp, damping, armature = default_gains(10, 0.01, 5e-4)
    assert kp == pytest.approx(5e-4 * 9.81 * 0.01 * 55**2 / (2 * 2e-3))
    assert math.sqrt(kp / armature) == pytest.approx(40.0)
    assert damping == pytest.approx(2 * math.sqrt(kp * armature))
    cfg = ChainConfig(n_links=10, kp_nm_per_rad=3.0, damping_nms_per_rad=0.0)
    assert cfg.kp_nm_per_rad == 3.0 and cfg.damping_nms_per_rad == 0.0
    assert cfg.armature_kgm2 == pytest.approx(3.0 / 1600)


def test_build_spec_returns_an_editable_spec():
    spec = build_spec(ChainConfig(n_links=3))
    assert isinstance(spec, mujoco.MjSpec)
    assert spec.joint("joint2") is not None


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_links=0), "n_links"),
    (dict(n_links=-3), "n_links"),
    (dict(n_links=3, link_length_m=-0.01), "link_length_m"),
    (dict(n_links=3, link_length_m=0.0), "link_length_m"),
    (dict(n_links=3, mode="teleport"), "mode"),
    (dict(n_links=3, link_radius_m=0.0), "link_radius_m"),
    (dict(n_links=3, kp_nm_per_rad=0.0), "kp_nm_per_rad"),
    (dict(n_links=3, damping_nms_per_rad=-1.0), "damping_nms_per_rad"),
    (dict(n_links=3, armature_kgm2=float("nan")), "armature_kgm2"),
    (dict(n_links=3, timestep_s=0.0), "timestep_s"),
    (dict(n_links=3, obstacles=("box",)), "obstacles"),
])
def test_bad_config_raises_naming_the_parameter(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        ChainConfig(**kwargs)


@pytest.mark.parametrize("args, name", [
    (((0.0, 0.0), (0.0, 0.01)), "half_size_m"),
    (((float("nan"), 0.0), (0.01, 0.01)), "center_m"),
    (((0.0, 0.0, 0.0), (0.01, 0.01)), "center_m"),
])
def test_bad_box_raises(args, name):
    with pytest.raises(ParameterError, match=name):
        Box(*args)
