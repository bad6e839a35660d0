"""The example scripts that reproduce the papers' figures and tables, imported by path."""

import importlib.util
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _load(name):
    path = EXAMPLES / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"examples_{name}", path)
    module = importlib.util.module_from_spec(spec)
    # registered before running: dataclasses look their module up in sys.modules
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def off_switch():
    return _load("cirl_off_switch")


@pytest.fixture(scope="module")
def paperclip():
    return _load("cirl_paperclip")


@pytest.fixture(scope="module")
def teaching():
    return _load("cirl_teaching")


# ---------------------------------------------------------------------- off-switch figures
def test_off_switch_figures_have_the_papers_shapes(off_switch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = off_switch.plot_delta_rational(
        sigmas=np.linspace(0, 2, 11), means=np.linspace(-1, 1, 9)
    )
    assert len(ax) == 2 and len(ax[0].lines) == 5
    y = ax[0].lines[2].get_ydata()  # E[U_a] = 0: sigma / sqrt(2 pi)
    np.testing.assert_allclose(y, np.linspace(0, 2, 11) / np.sqrt(2 * np.pi), atol=1e-12)
    fig2, ax2 = off_switch.plot_delta_noisy(
        sigmas=np.linspace(0.05, 1, 8), temperatures=np.linspace(0.05, 1, 8)
    )
    assert len(ax2) == 3
    # the Delta = 0 boundary is drawn where Delta changes sign (E[U_a] = +-1/4), not at 0
    assert len(ax2[0].collections) > 1 and len(ax2[2].collections) > 1
    assert len(ax2[1].collections) == 1
    plt.close(fig)
    plt.close(fig2)


# ---------------------------------------------------------------------- paperclip table
LO, HI = Fraction(41, 92), Fraction(51, 92)  # the paper's thresholds
MIDPOINTS = [Fraction(2 * k + 1, 184) for k in range(92)]


def _exact_value(choice):
    """Mean over the grid of H's plus R's reward, with R's paper response, in Fractions."""
    resp = {0: (0, 90), 1: (50, 50), 2: (90, 0)}
    own = {0: (0, 2), 1: (1, 1), 2: (2, 0)}
    total = Fraction(0)
    for th, c in zip(MIDPOINTS, choice, strict=True):
        (p1, q1), (p2, q2) = own[c], resp[c]
        total += (p1 + p2) * th + (q1 + q2) * (1 - th)
    return total / len(MIDPOINTS)


def test_paperclip_solvers_reproduce_the_papers_thresholds(paperclip):
    ana = paperclip.paperclip_analysis(92)
    # (0,2) -> (0,90), (1,1) -> (50,50), (2,0) -> (90,0)
    assert ana.robot_response == [0, 1, 2]
    expected = [1 if LO <= th <= HI else (0 if th < LO else 2) for th in MIDPOINTS]
    assert ana.human_choice.tolist() == expected
    assert ana.human_choice.tolist().count(1) == 10  # (2k+1)/184 in [82/184, 102/184]


def test_paperclip_exact_arithmetic_agrees_with_the_paper(paperclip):
    ex = paperclip.paperclip_exact(92)
    assert ex.robot_response == [0, 1, 2]
    assert ex.intervals == {0: (Fraction(0), LO), 1: (LO, HI), 2: (HI, Fraction(1))}
    assert ex.dbe_choice == [0 if th < Fraction(1, 2) else 2 for th in MIDPOINTS]
    # posterior means after (0,2) and (2,0): E[theta | theta < 1/2] = 1/4 on the midpoints
    assert ex.posterior_means[0] == Fraction(1, 4) and ex.posterior_means[2] == Fraction(3, 4)
    assert ex.posterior_means[1] is None  # DBE never makes one of each
    assert ex.dbe_value == _exact_value(ex.dbe_choice) == 69
    human = [1 if LO <= th <= HI else (0 if th < LO else 2) for th in MIDPOINTS]
    assert ex.human_choice == human
    assert ex.best_response_value == _exact_value(human) > ex.dbe_value


def test_paperclip_float_solvers_match_the_exact_values(paperclip):
    ana = paperclip.paperclip_analysis(92)
    ex = paperclip.paperclip_exact(92)
    assert ana.dbe_value == pytest.approx(float(ex.dbe_value), abs=1e-9)
    assert ana.best_response_value == pytest.approx(float(ex.best_response_value), abs=1e-9)
    assert ana.best_response_value > ana.dbe_value
    # the optimum is at least the new pair; on this grid the new pair is optimal
    assert ana.optimal_value >= ana.best_response_value - 1e-9
    assert ana.optimal_value == pytest.approx(float(ex.best_response_value), abs=1e-9)
    lo, hi = ana.one_of_each_interval()
    assert float(LO) <= lo and hi <= float(HI)


def test_paperclip_script_prints_the_table(paperclip, capsys):
    paperclip.main(92)
    out = capsys.readouterr().out
    assert "[41/92, 51/92]" in out and "6373/92" in out


# ---------------------------------------------------------------------- teaching table
def test_instructive_beats_dbe_on_all_three_measures(teaching):
    res = teaching.run_teaching_experiment(n_thetas=100, rng=2024)
    assert res.thetas.shape == (100, 3)
    for measure in (res.regret, res.kl, res.theta_error):
        d, i = measure["dbe"], measure["instructive"]
        assert i.mean() < d.mean()
        # paired one-sided Wilcoxon signed-rank test, instructive smaller
        diff = (i - d)[i != d]
        assert stats.wilcoxon(diff, alternative="less").pvalue < 1e-3
    assert np.all(res.regret["dbe"] >= 0) and np.all(res.regret["instructive"] >= 0)
    rows = {r["measure"]: r for r in res.summary()}
    assert set(rows) == {"regret", "kl", "theta_error"}
    assert "instructive" in res.table()


def test_teaching_experiment_arguments(teaching):
    with pytest.raises(ValueError, match="either world or world settings"):
        teaching.run_teaching_experiment(world=teaching.teaching_world(), grid_size=4)
    res = teaching.run_teaching_experiment(n_thetas=2, deployment_starts=3, rng=0, horizon=3)
    assert res.settings["horizon"] == 3 and res.settings["deployment_starts"] == 3
