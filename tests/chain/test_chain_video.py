"""pneugym.video: MP4/GIF writing (read back with imageio) and the pressure side panel."""

import gc
import warnings

import imageio.v2 as imageio
import imageio.v3 as iio
import numpy as np
import pytest

from pneugym.chain import viridis
from pneugym.errors import ParameterError
from pneugym.video import compose_with_panel, frames_with_panel, pressure_panel, write_video


def _frames(n, h=48, w=64):
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    return [np.roll(base, 3 * k, axis=1) for k in range(n)]


def _read_mp4(path):
    """(frames, fps) read back with imageio's ffmpeg plugin.  Its reader leaves a pipe to the
    garbage collector (a ResourceWarning that is not ours): collect it here, with that ignored."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        with imageio.get_reader(path, format="FFMPEG") as reader:
            frames = [f for f in reader]
            fps = reader.get_meta_data()["fps"]
        del reader
        gc.collect()
    return frames, fps


def test_mp4_written_and_read_back(tmp_path):
    path = write_video(tmp_path / "out.mp4", iter(_frames(12)), fps=24)
    frames, fps = _read_mp4(path)
    assert len(frames) == 12 and frames[0].shape == (48, 64, 3)
    assert fps == pytest.approx(24)


def test_mp4_odd_size_is_padded_to_even(tmp_path):
    path = write_video(tmp_path / "odd.mp4", _frames(3, h=47, w=63))
    frames, _ = _read_mp4(path)
    assert {f.shape for f in frames} == {(48, 64, 3)}


def test_gif_written_and_read_back(tmp_path):
    path = write_video(tmp_path / "sub" / "out.GIF", _frames(7), fps=20)
    frames = iio.imread(path, index=None)
    assert frames.shape == (7, 48, 64, 3)
    assert iio.immeta(path)["duration"] == 50


def test_rendered_frames_to_video(tmp_path):
    from pneugym.chain import ChainScene

    with ChainScene(n_links=5) as scene:
        frames = []
        for k in range(4):
            scene.set_targets(np.full(5, 0.05 * k))
            scene.advance()
            frames.append(scene.render(80, 60))
    path = write_video(tmp_path / "chain.mp4", frames_with_panel(frames, [np.full(5, 1e4)] * 4,
                                                                 p_max=1e5), fps=10)
    frames, _ = _read_mp4(path)
    assert [f.shape for f in frames] == [(60, 110, 3)] * 4


@pytest.mark.parametrize("name", ["out.avi", "out", "out.png"])
def test_unknown_suffix_is_rejected(tmp_path, name):
    with pytest.raises(ParameterError, match="path"):
        write_video(tmp_path / name, _frames(2))


def test_bad_frames_are_rejected(tmp_path):
    with pytest.raises(ParameterError, match="at least one frame"):
        write_video(tmp_path / "a.gif", [])
    with pytest.raises(ParameterError, match="uint8"):
        write_video(tmp_path / "a.gif", [np.zeros((8, 8, 3))])
    with pytest.raises(ParameterError, match="same shape"):
        write_video(tmp_path / "a.mp4",
                    [np.zeros((8, 8, 3), np.uint8), np.zeros((8, 10, 3), np.uint8)])
    with pytest.raises(ParameterError, match="fps"):
        write_video(tmp_path / "a.gif", _frames(2), fps=0)


def test_pressure_panel_draws_coloured_bars():
    p = np.array([2e5, 1e5, 0.0, -5e4])
    panel = pressure_panel(p, 2e5, height=100, width=80, p_min=-1e5)
    assert panel.shape == (100, 80, 3) and panel.dtype == np.uint8
    yellow = np.round(viridis(1.0) * 255).astype(int)
    col_first = panel[:, 5 + 4].astype(int)  # inside the first bar (inlet side)
    assert (np.abs(col_first - yellow).sum(axis=1) < 6).sum() > 50  # tall, full-pressure bar
    col_half = panel[:, 5 + 20 + 4].astype(int)
    half = np.round(viridis(0.5) * 255).astype(int)
    assert 20 < (np.abs(col_half - half).sum(axis=1) < 6).sum() < 40


def test_composer_puts_panel_on_the_right():
    frame = np.zeros((60, 80, 3), np.uint8)
    out = compose_with_panel(frame, np.full(3, 5e4), 1e5)
    assert out.shape == (60, 110, 3)
    assert np.all(out[:, :80] == 0) and out[:, 80:].mean() > 100
    assert compose_with_panel(frame, [1.0], 1.0, panel_width=50).shape == (60, 130, 3)
    with pytest.raises(ParameterError, match=r"\bp\b"):
        compose_with_panel(frame, [np.nan], 1.0)
    with pytest.raises(ParameterError, match="p_max"):
        compose_with_panel(frame, [1.0], 0.0)
    with pytest.raises(ParameterError, match="same length"):
        list(frames_with_panel([frame, frame], [[1.0]], 1.0))


def test_labelled_panel_shows_unit_time_and_inlet_state():
    """19.10: the panel names its unit, the time and the valve/inlet state; each label is
    drawn (ink in the header) and changes the pixels when its value changes."""
    from pneugym.video import draw_text, inlet_text, text_width

    p = np.linspace(1e5, 2e4, 10)
    plain = pressure_panel(p, 1e5, 240, 160)
    a = pressure_panel(p, 1e5, 240, 160, labels=True, time_s=1.0, inlet="valve supply")
    b = pressure_panel(p, 1e5, 240, 160, labels=True, time_s=2.5, inlet="valve supply")
    c = pressure_panel(p, 1e5, 240, 160, labels=True, time_s=1.0, inlet="valve vent")
    header = slice(0, 30)
    assert (a[header] == 40).any() and not (plain[header] == 40).any()
    assert (a[header] != b[header]).any() and (a[header] != c[header]).any()
    assert (a[30:] == b[30:]).all()  # only the header depends on the time
    one = np.full((5, 3, 3), 246, np.uint8)
    assert draw_text(one, "1", 0, 0) == 4 and (one[:, 1] == 40).all()  # the stem of a "1"
    assert text_width("t = 1.00 s") == 39
    assert inlet_text(8e4) == "inlet 0.80 bar" and inlet_text(500.0) == "inlet 0.50 kPa"
    tiny = pressure_panel(p, 1e5, 20, 12, labels=True, time_s=1.0)  # too small: no text
    np.testing.assert_array_equal(tiny, pressure_panel(p, 1e5, 20, 12))


def test_frames_with_panel_takes_times_and_inlets_per_frame():
    frame = np.zeros((120, 160, 3), np.uint8)
    out = list(frames_with_panel([frame, frame], [[1e4], [2e4]], 1e5, times=[0.0, 0.05],
                                 inlets=["hold", 5e4]))
    assert len(out) == 2 and out[0].shape == (120, 220, 3)
    with pytest.raises(ParameterError, match="one entry per frame"):
        list(frames_with_panel([frame, frame], [[1e4], [2e4]], 1e5, times=[0.0]))
