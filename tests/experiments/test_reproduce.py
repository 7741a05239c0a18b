"""Paper reproductions: every FIG writes valid JSON with the documented keys and shapes, and
the numbers the paper states hold (Fig. 4 long-wave convergence, Fig. 11 fronts, ...)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pneugym.cli import main
from pneugym.errors import ParameterError
from pneugym.experiments import reproduce as rp
from pneugym.fluid import analytic as an

CASES = ("N10_resolved", "N10_longwave", "N30_resolved", "N30_longwave")


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    """All figures in quick mode, through the CLI, into one folder."""
    out = tmp_path_factory.mktemp("paper")
    assert main(["reproduce", "all", "--out", str(out), "--quick"]) == 0
    return out


def _load(out, fig):
    path = Path(out) / f"{fig}.json"
    data = json.loads(path.read_text())  # strict JSON (no NaN) by construction
    png = Path(out) / f"{fig}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size < 200_000
    assert data["figure"] == fig and data["quick"] is True and "paper" in data
    return data


@pytest.mark.parametrize("fig", ["fig4", "fig5"])
def test_fig4_fig5_keys_and_shapes(quick_out, fig):
    d = _load(quick_out, fig)
    t = d["t"]
    assert t == list(rp.FIG4_TIMES_QUICK)
    for case in CASES:
        n = int(case[1:3])
        assert np.array(d[case]["x_bladder"]).shape == (n,)
        p = np.array(d[case]["p_bladder"])
        assert p.shape == (len(t), n)
        assert np.all(p >= -1.0) and np.all(p <= 1e5 + 1.0)  # Pa gauge, inlet step to 1 bar
        assert np.all(np.diff(p, axis=0) > 0)  # filling: every bladder rises with time
    if fig == "fig5":
        for case in CASES:
            n = int(case[1:3])
            assert np.array(d[case]["chain_x"]).shape == (len(t), n + 1)
            assert np.array(d[case]["tip"]["heading"]).shape == (len(t),)
        assert d["actuation_delay_s"]["N10_resolved"] > 1.0  # the paper's delay of seconds


def test_fig4_longwave_difference_shrinks_from_10_to_30_bladders():
    d = rp.fig4(quick=True)
    c = d["comparison"]
    assert c["N30"]["max_abs_diff_pa"] < 0.5 * c["N10"]["max_abs_diff_pa"]
    assert c["N30"]["rms_diff_pa"] < 0.5 * c["N10"]["rms_diff_pa"]
    assert d["longwave_better_for_30"] is True
    for case in CASES:
        assert d[case]["mass_balance_error"] < 1e-10


def test_fig7_keys_and_claims(quick_out):
    d = _load(quick_out, "fig7")
    assert d["cases"] == ["PiE1_PiP0.01", "PiE1000_PiP0.01"]
    for key in d["cases"]:
        c = d[key]
        nx = len(c["X"])
        assert len(c["P_compressible"]) == len(c["P_incompressible"]) == nx
        assert np.array(c["chain_compressible"]).shape == (26, 2)  # 25 bladders
        assert c["P_compressible"][0] == 1.0 and c["P_compressible"][-1] == 0.0  # docs/model.md C2
        assert c["compressible_bends_more"] and c["delta_D_tip_percent"] > 0
    # the stiffer channel shows the larger compressibility effect (paper, Fig. 7 text)
    assert d["PiE1000_PiP0.01"]["delta_D_tip_percent"] > d["PiE1_PiP0.01"]["delta_D_tip_percent"]
    cc = d["cross_check"]
    assert (cc["pi_E"], cc["pi_P"]) == (1.0, 0.01)
    assert cc["max_abs_diff_P"] < 1e-9  # time-stepped Eq. 30 reaches Eq. 33
    assert cc["last_chunk_change"] < 1e-11


def test_fig8_keys_and_paper_trends(quick_out):
    d = _load(quick_out, "fig8")
    a, b = d["a"], d["b"]
    assert np.array(a["delta_D_tip_percent"]).shape == (len(a["pi_P_curves"]), len(a["pi_E"]))
    assert np.array(b["delta_D_tip_percent"]).shape == (len(b["pi_E_curves"]), len(b["pi_P"]))
    assert all(d["checks"][k] for k in d["checks"] if k != "max_percent")


def test_delta_d_tip_definition():
    """Small-angle limit: ΔD = ∫(1-X)(P_c - P_i) / ∫(1-X) P_i, and the rigid-incompressible
    profile is linear, so ∫(1-X)^2 dX = 1/3 is the denominator."""
    X = np.linspace(0, 1, 20001)
    pc = an.steady_profile(X, 1e6, 0.5)
    want = 100 * np.trapezoid((1 - X) * (pc - (1 - X)), X) / (1 / 3)
    assert rp.delta_d_tip_percent(1e6, 0.5, kappa=0.0) == pytest.approx(want, rel=1e-4)
    # incompressible gas (Π_P -> ∞) makes no difference
    assert abs(rp.delta_d_tip_percent(10.0, 1e6)) < 1e-3


def test_fig10_parameters_are_the_fem_case(quick_out):
    d = _load(quick_out, "fig10")
    assert d["pi_E"] == pytest.approx(100.0) and d["pi_P"] == pytest.approx(0.1)
    p = np.array(d["p_compressible_pa"])
    assert p[0] == pytest.approx(1.01e6) and p[-1] == 0.0
    assert len(d["x_m"]) == len(p) == len(d["p_incompressible_pa"])
    assert d["x_m"][-1] == pytest.approx(1.4e-4)
    assert d["max_difference_pa"] > 0


def test_fig11_keys(quick_out):
    d = _load(quick_out, "fig11")
    names = [r["name"] for r in d["regimes"]]
    assert names == ["viscous-elastic-compressible", "viscous-elastic", "viscous-compressible",
                     "linearized"]
    for r in d["regimes"]:
        for k in ("C", "m", "n", "eta_front_similarity", "eta_front_pde"):
            assert isinstance(r[k], float) and math.isfinite(r[k])
        assert r["eta_front_similarity"] == round(r["eta_front_similarity"], 3)


def test_fig11_front_constants_from_ode_and_pde_agree_to_three_digits():
    d = rp.fig11(quick=False)
    got = {r["name"]: r for r in d["regimes"]}
    for r in d["regimes"]:
        assert r["eta_front_similarity"] == r["eta_front_pde"], r["name"]
        assert abs(r["eta_front_similarity_full"] - r["eta_front_pde_full"]) < 5e-4, r["name"]
    assert got["viscous-elastic-compressible"]["eta_front_similarity"] == 0.330
    assert got["viscous-elastic"]["eta_front_similarity"] == 0.321
    assert got["viscous-compressible"]["eta_front_similarity"] == 0.571
    lin = got["linearized"]  # erfc: the 5 % level with C = 1/8 (docs/model.md C8)
    assert lin["eta_front_similarity"] == 0.980
    assert (lin["C"], lin["m"], lin["n"]) == (0.125, 1.0, 1.0)


def test_bad_figure_is_a_clear_error(tmp_path, capsys):
    assert main(["reproduce", "fig6", "--out", str(tmp_path)]) == 2
    assert "FIG must be one of" in capsys.readouterr().err


def test_docs_figures_are_small():
    docs = Path(__file__).resolve().parents[2] / "docs"
    pngs = sorted(docs.glob("fig*.png"))
    if not pngs:
        pytest.skip("docs/fig*.png not generated")
    for png in pngs:
        assert png.stat().st_size < 200_000, png.name


def test_heat_front_uses_the_public_pme_solver_which_matches_erfc_at_m1():
    """Fig. 11's linear front runs on analytic.pme_solve (the old private name is an alias)."""
    from scipy.special import erfc

    assert an._pme_run is an.pme_solve
    C, T = 0.125, 1.0
    X, Q = an.pme_solve(C, 1.0, T, 200, 0.01, 8.0 * math.sqrt(C * T))
    np.testing.assert_allclose(Q, erfc(X / (2.0 * math.sqrt(C * T))), atol=2e-3)
    eta, X2, Q2 = rp.heat_front_pde(C, 0.05, cells=200, growth=0.01, profile=True)
    np.testing.assert_array_equal(Q2, Q)
    assert eta == pytest.approx(2.0 * math.sqrt(C) * 1.3859, rel=5e-3)  # erfc(1.3859) = 0.05
    with pytest.raises(ParameterError, match="cells"):
        an.pme_solve(C, 1.0, T, 5, 0.01, 1.0)
