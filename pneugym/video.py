"""Write frames to MP4 or GIF, and draw a bladder-pressure panel beside each frame.

The container follows the file suffix: ``.mp4`` (H.264 through the ffmpeg that ships with
imageio-ffmpeg; frames are streamed, never all held) or ``.gif`` (Pillow).  The panel is
plain numpy (a few tens of microseconds per frame), no matplotlib; its labels (axis units,
time, inlet or valve state) use a built-in 3x5 pixel font.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from pneugym.chain.colormap import pressure_rgb
from pneugym.errors import ParameterError, check_finite, check_int, check_positive

VIDEO_SUFFIXES = (".mp4", ".gif")

_BACKGROUND = 246
_AXIS = 90
_GRID = 215
_TEXT = 40

# 3x5 pixel glyphs, rows top to bottom, "1" = ink (text is drawn upper-case).
_GLYPHS = {
    "A": "010101111101101", "B": "110101110101110", "C": "011100100100011", "D": "110101101101110",
    "E": "111100110100111", "F": "111100110100100", "G": "011100101101011", "H": "101101111101101",
    "I": "111010010010111", "J": "001001001101010", "K": "101101110101101", "L": "100100100100111",
    "M": "101111111101101", "N": "110101101101101", "O": "010101101101010", "P": "110101110100100",
    "Q": "010101101110011", "R": "110101110101101", "S": "011100010001110", "T": "111010010010010",
    "U": "101101101101111", "V": "101101101101010", "W": "101101111111101", "X": "101101010101101",
    "Y": "101101010010010", "Z": "111001010100111", "0": "111101101101111", "1": "010110010010111",
    "2": "110001010100111", "3": "110001010001110", "4": "101101111001001", "5": "111100110001110",
    "6": "011100111101111", "7": "111001010010010", "8": "111101111101111", "9": "111101111001110",
    ".": "000000000000010", ",": "000000000010100", "-": "000000111000000", "+": "000010111010000",
    ":": "000010000010000",
    "/": "001001010100100", "=": "000111000111000", "(": "010100100100010", ")": "010001001001010",
    " ": "000000000000000",
}


def draw_text(image: np.ndarray, text: str, row: int, col: int, scale: int = 1,
              color: int = _TEXT) -> int:
    """Draw ``text`` (upper-cased; unknown characters as blanks) into ``image`` in place,
    top-left corner at (row, col), each font pixel ``scale`` x ``scale``; clipped to the
    image. Returns the column after the text."""
    h, w = image.shape[:2]
    for ch in str(text).upper():
        bits = np.array([c == "1" for c in _GLYPHS.get(ch, _GLYPHS[" "])]).reshape(5, 3)
        glyph = np.kron(bits, np.ones((scale, scale), bool))
        r1, c1 = min(h, row + glyph.shape[0]), min(w, col + glyph.shape[1])
        if row < h and col < w and r1 > row and c1 > col:
            region = image[row:r1, col:c1]
            region[glyph[:r1 - row, :c1 - col]] = color
        col += 4 * scale
    return col


def text_width(text: str, scale: int = 1) -> int:
    """Width in pixels of :func:`draw_text` of ``text``."""
    return max(0, 4 * scale * len(str(text)) - scale)


def pressure_unit(p_max: float) -> tuple[str, float]:
    """("bar", 1e5) for panels up to >= 0.1 bar, else ("kPa", 1e3): the axis unit, Pa each."""
    return ("bar", 1e5) if abs(p_max) >= 1e4 else ("kPa", 1e3)


def inlet_text(inlet) -> str:
    """The inlet line of a panel: a string as given (e.g. "valve supply"), a number as a
    gauge pressure in Pa."""
    if isinstance(inlet, str):
        return inlet
    value = float(inlet)
    unit, scale = pressure_unit(value if value else 1e5)
    return f"inlet {value / scale:.2f} {unit}"


def _check_frame(frame, shape=None) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise ParameterError(f"frames must be uint8 arrays of shape (height, width, 3), got "
                             f"dtype {arr.dtype} and shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ParameterError(f"all frames must have the same shape {shape}, got {arr.shape}")
    return arr


def _pad_even(frame: np.ndarray) -> np.ndarray:
    """H.264 in yuv420p needs even sizes: repeat the last row/column when odd."""
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_video(path, frames: Iterable, fps: float = 30.0) -> Path:
    """Write uint8 (H, W, 3) ``frames`` (list or iterator) to ``path``; returns the path.

    ``.mp4``: H.264/yuv420p, odd sizes padded by one edge row/column.  ``.gif``: looping,
    frame duration round(1000 / fps) ms (GIF counts in 10 ms, so players may round it).
    At least one frame is required.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ParameterError(f"path must end in one of {', '.join(VIDEO_SUFFIXES)}, got "
                             f"{str(path)!r}")
    fps = check_positive("fps", fps, "frames/s")
    iterator = iter(frames)
    try:
        first = _check_frame(next(iterator))
    except StopIteration:
        raise ParameterError("frames must contain at least one frame") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        _write_mp4(path, first, iterator, fps)
    else:
        _write_gif(path, first, iterator, fps)
    return path


def _write_mp4(path: Path, first: np.ndarray, rest: Iterator, fps: float) -> None:
    import imageio.v2 as imageio

    writer = imageio.get_writer(str(path), format="FFMPEG", fps=fps, codec="libx264",
                                pixelformat="yuv420p", macro_block_size=1,
                                ffmpeg_log_level="error")
    try:
        writer.append_data(_pad_even(first))
        for frame in rest:
            writer.append_data(_pad_even(_check_frame(frame, first.shape)))
    finally:
        writer.close()


def _write_gif(path: Path, first: np.ndarray, rest: Iterator, fps: float) -> None:
    import imageio.v3 as iio

    duration_ms = max(1, round(1000.0 / fps))
    with iio.imopen(str(path), "w", plugin="pillow") as file:
        file.write(first, is_batch=False, duration=duration_ms, loop=0)
        for frame in rest:
            file.write(_check_frame(frame, first.shape), is_batch=False,
                       duration=duration_ms, loop=0)


def pressure_panel(p, p_max: float, height: int, width: int, *, p_min: float = 0.0,
                   labels: bool = False, time_s: float | None = None, inlet=None) -> np.ndarray:
    """uint8 (height, width, 3) bar chart of bladder pressures along the actuator.

    Bladder 1 (inlet side) is on the left.  The vertical axis runs from ``p_min`` (bottom)
    to ``p_max`` (top), in Pa gauge; bars start at 0 Pa (or ``p_min`` if that is above 0),
    are clipped to the axis, and have the links' colours (viridis, 0 -> p_max).  Light grid
    lines mark quarters of the axis; the dark horizontal line is 0 Pa.

    ``labels``: a header with the axis unit ("gauge p, bar" or kPa), the time ``time_s``
    (s) and the ``inlet`` state (a string such as "valve supply", or a pressure in Pa), the
    axis' top and bottom values, and "bladder 1 ... N" under the bars.
    """
    p = np.asarray(check_finite("p", p), dtype=float)
    if p.ndim != 1 or p.size == 0:
        raise ParameterError(f"p must be a 1-D array of bladder pressures (Pa), got shape "
                             f"{p.shape}")
    p_max = check_finite("p_max", p_max)
    p_min = check_finite("p_min", p_min)
    if not p_max > p_min:
        raise ParameterError(f"p_max must be > p_min, got p_max={p_max:g}, p_min={p_min:g}")
    height = check_int("height", height, low=8)
    width = check_int("width", width, low=8)

    panel = np.full((height, width, 3), _BACKGROUND, dtype=np.uint8)
    margin = max(2, min(height, width) // 20)
    top, bottom = margin, height - margin           # rows [top, bottom) are the plot
    left, right = margin, width - margin
    text = None
    if labels:
        text = _label_layout(p.size, p_max, p_min, height, width, margin, time_s, inlet)
        if text is not None:
            top, bottom, left = text["top"], text["bottom"], text["left"]
    plot_h, plot_w = bottom - top, right - left

    def row_of(value):  # pressure -> row (float), p_max at `top`, p_min at `bottom`
        u = (np.clip(value, p_min, p_max) - p_min) / (p_max - p_min)
        return bottom - u * plot_h

    for q in (0.25, 0.5, 0.75, 1.0):
        r = int(round(bottom - q * plot_h))
        panel[min(r, bottom - 1), left:right] = _GRID

    # Column -> bladder, with a one-pixel gap between bars when they are wide enough.
    cols = np.arange(plot_w)
    bladder = np.minimum(cols * p.size // plot_w, p.size - 1)
    edges = np.arange(p.size + 1) * plot_w // p.size
    gap = (plot_w // p.size) >= 4
    is_gap = gap & np.isin(cols, edges[1:] - 1)
    base_row = row_of(max(0.0, p_min))
    bar_row = row_of(p)[bladder]
    rows = np.arange(plot_h)[:, None] + top + 0.5
    lo, hi = np.minimum(bar_row, base_row), np.maximum(bar_row, base_row)
    mask = (rows >= lo) & (rows < hi) & ~is_gap
    rgb = (pressure_rgb(p, p_max if p_max > 0 else 1.0) * 255).astype(np.uint8)[bladder]
    plot = panel[top:bottom, left:right]
    plot[mask] = np.broadcast_to(rgb, (plot_h, plot_w, 3))[mask]

    zero = int(min(bottom - 1, row_of(max(0.0, p_min))))
    panel[zero, left:right] = _AXIS
    panel[top:bottom, left] = _AXIS
    if text is not None:
        s, lh = text["scale"], text["line"]
        for k, line in enumerate(text["header"]):
            draw_text(panel, line, margin + k * lh, margin, s)
        for value, row in ((p_max, top), (p_min, bottom - 5 * s)):
            label = text["tick"](value)
            draw_text(panel, label, row, left - s - text_width(label, s) - s, s)
        draw_text(panel, f"bladder 1-{p.size}", bottom + s + 1, left, s)
    return panel


def _label_layout(n, p_max, p_min, height, width, margin, time_s, inlet):
    """Rows and columns of the labelled panel; None when it is too small for text."""
    scale = max(1, min(height, 2 * width) // 160)
    line = 6 * scale + 1
    unit, unit_pa = pressure_unit(max(abs(p_max), abs(p_min)))
    header = [f"gauge p, {unit}"]
    if time_s is not None:
        header.append(f"t = {float(time_s):.2f} s")
    if inlet is not None:
        header.append(inlet_text(inlet))

    def tick(value):
        return f"{value / unit_pa:.2f}".rstrip("0").rstrip(".") if value else "0"

    left = margin + max(text_width(tick(p_max), scale), text_width(tick(p_min), scale)) + 2 * scale
    top = margin + len(header) * line + 2 * scale
    bottom = height - margin - line
    if bottom - top < 8 or width - margin - left < n:
        return None
    return {"scale": scale, "line": line, "header": header, "tick": tick, "top": top,
            "bottom": bottom, "left": left}


def compose_with_panel(frame, p, p_max: float, *, panel_width: int | None = None,
                       p_min: float = 0.0, time_s: float | None = None, inlet=None,
                       labels: bool = True) -> np.ndarray:
    """``frame`` with :func:`pressure_panel` of ``p`` on its right (same height), labelled
    (axis unit and values, ``time_s`` in s, the ``inlet`` state) unless ``labels=False``.

    ``panel_width`` defaults to half the frame height.
    """
    frame = _check_frame(frame)
    h = frame.shape[0]
    panel_width = max(8, h // 2) if panel_width is None else panel_width
    panel = pressure_panel(p, p_max, h, panel_width, p_min=p_min, labels=labels, time_s=time_s,
                           inlet=inlet)
    return np.concatenate([frame, panel], axis=1)


def frames_with_panel(frames: Iterable, pressures: Iterable, p_max: float, *,
                      times: Iterable | None = None, inlets: Iterable | None = None,
                      **kwargs) -> Iterator:
    """Lazily apply :func:`compose_with_panel` to matching frames and pressure vectors (and,
    if given, times in s and inlet states, one per frame).

    ParameterError if one runs out before the other."""
    sentinel = object()
    frames, pressures = iter(frames), iter(pressures)
    times = None if times is None else iter(times)
    inlets = None if inlets is None else iter(inlets)
    while True:
        frame, p = next(frames, sentinel), next(pressures, sentinel)
        if frame is sentinel and p is sentinel:
            return
        if frame is sentinel or p is sentinel:
            raise ParameterError("frames and pressures must have the same length")
        t = None if times is None else next(times, sentinel)
        inlet = None if inlets is None else next(inlets, sentinel)
        if t is sentinel or inlet is sentinel:
            raise ParameterError("times and inlets must have one entry per frame")
        yield compose_with_panel(frame, p, p_max, time_s=t, inlet=inlet, **kwargs)
