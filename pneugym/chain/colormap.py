"""The fixed pressure colormap of the links and the side panel (no matplotlib at run time).

A 17-point sampling of matplotlib's *viridis*, linearly interpolated: 0 Pa gauge (and
anything below) is dark purple, ``p_max`` (and anything above) is yellow.
"""

from __future__ import annotations

import numpy as np

from pneugym.errors import check_finite, check_positive

_VIRIDIS_17 = np.array([
    [0.2670, 0.0049, 0.3294], [0.2823, 0.0950, 0.4173], [0.2788, 0.1755, 0.4834],
    [0.2590, 0.2515, 0.5247], [0.2297, 0.3224, 0.5457], [0.1994, 0.3876, 0.5546],
    [0.1727, 0.4488, 0.5579], [0.1490, 0.5081, 0.5572], [0.1276, 0.5669, 0.5506],
    [0.1206, 0.6258, 0.5335], [0.1579, 0.6838, 0.5017], [0.2461, 0.7389, 0.4520],
    [0.3692, 0.7889, 0.3829], [0.5160, 0.8312, 0.2943], [0.6785, 0.8637, 0.1895],
    [0.8456, 0.8873, 0.0997], [0.9932, 0.9062, 0.1439],
])
_KNOTS = np.linspace(0.0, 1.0, len(_VIRIDIS_17))


def viridis(u) -> np.ndarray:
    """RGB in [0, 1], shape ``u.shape + (3,)``, for ``u`` in [0, 1] (clipped)."""
    u = np.clip(np.asarray(check_finite("u", u), dtype=float), 0.0, 1.0)
    return np.stack([np.interp(u, _KNOTS, _VIRIDIS_17[:, k]) for k in range(3)], axis=-1)


def pressure_rgb(p, p_max: float) -> np.ndarray:
    """Colour of gauge pressure ``p`` (Pa): viridis(p / p_max), clipped to [0, p_max]."""
    p_max = check_positive("p_max", p_max, "Pa")
    return viridis(np.asarray(check_finite("p", p), dtype=float) / p_max)
