"""Offscreen frames of the chain (MUJOCO_GL=egl from tests/conftest.py)."""

import numpy as np
import pytest

from pneugym.chain import ChainScene
from pneugym.errors import ParameterError
from pneugym.mechanics import Mechanics


@pytest.fixture(scope="module")
def scene():
    s = ChainScene(n_links=10)
    yield s
    s.close()


def test_frame_is_not_blank(scene):
    frame = scene.render(160, 120)
    assert scene.has_renderer
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50


def test_link_colours_change_with_pressure(scene):
    mech = Mechanics(10, scene.config.link_length_m)
    p_low, p_high = np.zeros(10), np.full(10, 2e5)
    scene.set_targets(mech.joint_angles(p_high))
    scene.advance()
    scene.set_pressure_colors(p_low, 2e5)
    low = scene.render(160, 120).astype(int)
    scene.set_pressure_colors(p_high, 2e5)
    high = scene.render(160, 120).astype(int)
    changed = np.abs(high - low).sum(axis=2) > 30
    assert 20 < changed.sum() < 0.2 * changed.size  # the links, not the whole picture
    # Low pressure is dark purple, high is yellow: the changed pixels got brighter and greener.
    assert high[changed][:, 1].mean() > low[changed][:, 1].mean() + 50


def test_pose_change_moves_pixels_and_both_cameras_render(scene):
    scene.set_targets(np.zeros(10))
    scene.advance()
    straight = scene.render(160, 120, camera="bend")
    scene.set_targets(np.full(10, 0.15))
    scene.advance()
    bent = scene.render(160, 120, camera="bend")
    assert np.abs(bent.astype(int) - straight).sum(axis=2).astype(bool).sum() > 50
    assert scene.render(160, 120, camera="side").shape == (120, 160, 3)


def test_size_change_and_large_frames(scene):
    big = scene.render(800, 600)  # beyond the template's 640x480 framebuffer: grown on demand
    assert big.shape == (600, 800, 3)
    assert scene.render(160, 120).shape == (120, 160, 3)


def test_bad_render_arguments(scene):
    with pytest.raises(ParameterError, match="camera"):
        scene.render(160, 120, camera="top")
    with pytest.raises(ParameterError, match="width"):
        scene.render(0, 120)
    with pytest.raises(ParameterError, match="height"):
        scene.render(160, 12.5)


def test_close_is_idempotent_and_rendering_can_resume():
    s = ChainScene(n_links=3)
    assert s._frames is None
    s.render(64, 48)
    assert s.has_renderer
    s.close()
    assert not s.has_renderer
    s.close()
    assert s.render(64, 48).shape == (48, 64, 3)
    s.close()
    with ChainScene(n_links=2) as t:
        t.render(32, 24)
    assert not t.has_renderer
    u = ChainScene(n_links=2)
    u.render(32, 24)
    del u  # __del__ frees the context without error
