"""Plot the ISO 6358 flow law of :mod:`pneugym.network.iso6358` (docs/network_iso6358.png).

    python -m pneugym.network.plot_iso6358 [OUT.png]

Left: q / (k p1) against r = p2/p1 for several b, with ISO 6358-3's own linear laminar
segment for comparison; right: a zoom on the laminar branch near r = 1, where pneugym's
C¹ quadratic replaces the kinked linear segment.
"""

from __future__ import annotations

import sys

import numpy as np

from pneugym.network.iso6358 import R_LAMINAR, iso6358_flow


def iso_linear_laminar(r, b):
    """ISO 6358-3's laminar segment f(r_lam) (1 - r)/(1 - r_lam), for comparison."""
    u = (R_LAMINAR - b) / (1 - b)
    return np.sqrt(1 - u * u) * (1 - r) / (1 - R_LAMINAR)


def main(out: str = "docs/network_iso6358.png") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10, 4))
    p1 = 1.0
    for b in (0.0, 0.3, 0.528, 0.8):
        r = np.linspace(1e-4, 1.0, 4001)
        q, _, _ = iso6358_flow(p1, r * p1, 1.0, b)
        ax.plot(r, q, label=f"b = {b:g}")
        rz = np.linspace(0.996, 1.0, 801)
        qz, _, _ = iso6358_flow(p1, rz * p1, 1.0, b)
        (line,) = zoom.plot(rz, qz, label=f"b = {b:g} (pneugym, C¹)")
        lam = rz >= R_LAMINAR
        zoom.plot(rz[lam], iso_linear_laminar(rz[lam], b), ":", color=line.get_color())
    ax.set_xlabel("pressure ratio r = p2 / p1")
    ax.set_ylabel("q / (k p1)")
    ax.set_title("ISO 6358: choked, subsonic, laminar")
    ax.legend()
    zoom.axvline(R_LAMINAR, color="grey", lw=0.5)
    zoom.set_xticks([0.996, 0.997, 0.998, 0.999, 1.0])
    zoom.set_xlabel("r (near 1)")
    zoom.set_title(f"laminar branch, r >= r_lam = {R_LAMINAR} (dotted: ISO 6358-3 linear)")
    zoom.title.set_fontsize(9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
