import logging
import sys

import arviz as az
import numpy as np
import pytest

from pymc_birl.cli import ESS_MIN, RHAT_MAX, main, run_demo


def test_help_documents_the_demo(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--draws" in out and "netcdf" in out


def test_demo_writes_its_outputs(tmp_path, capsys):
    code = main(
        [
            "demo",
            "--size",
            "3",
            "--draws",
            "40",
            "--tune",
            "40",
            "--chains",
            "1",
            "--no-progress",
            "--output",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "r_hat" in out and "matches the expert's optimal policy" in out
    for name in ("birl_gridworld.nc", "reward_map.png", "policy.png"):
        path = tmp_path / name
        assert path.exists() and path.stat().st_size > 1000
        assert str(path) in out
    # one chain of 40 draws is no converged posterior, and the demo says so
    assert "r_hat = n/a (one chain)" in out and "Not converged" in out


class _Stop(Exception):
    pass


@pytest.fixture
def no_sampling(monkeypatch):
    """The demo's sampling replaced by a failure: argument errors must come first."""
    import pymc_birl.inference as inference

    def fail(*args, **kwargs):
        raise AssertionError("the demo sampled although its arguments are invalid")

    monkeypatch.setattr(inference, "fit", fail)


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--size", "-3"),
        ("--size", "0"),
        ("--size", "2"),
        ("--size", "five"),
        ("--draws", "-5"),
        ("--draws", "0"),
        ("--tune", "-5"),
        ("--chains", "0"),
        ("--seed", "-1"),
        ("--seed", "1.5"),
    ],
)
def test_bad_numbers_end_in_one_line_naming_the_option(
    option, value, tmp_path, capsys, no_sampling
):
    # issue 22, item 6: these ended in tracebacks (--tune -5 naming draws, --chains 0 a
    # ZeroDivisionError inside PyMC) after the output folder was created
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["demo", option, value, "--output", str(out), "--no-progress"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"pymc-birl demo: error: argument {option}: must be an integer")
    assert repr(value) in err[-1]
    assert "Traceback" not in "\n".join(err)
    if option == "--tune":
        assert "draws" not in err[-1]
    assert not out.exists()


def test_an_unusable_output_folder_is_refused_before_anything_runs(
    tmp_path, capsys, monkeypatch, no_sampling
):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for output, why in [
        (blocker, "exists and is not a folder"),
        (blocker / "out", f"cannot be created: {blocker} is not a folder"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(["demo", "--output", str(output)])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err == f"pymc-birl demo: error: argument --output: {str(output)!r} {why}"
    import os

    real_access = os.access
    locked = tmp_path / "locked"
    locked.mkdir()
    # the tests may run as root, for whom every folder is writable: access() is faked
    monkeypatch.setattr(
        os, "access", lambda p, mode: str(p) != str(locked) and real_access(p, mode)
    )
    for output, why in [
        (locked, "is not writable"),
        (locked / "sub" / "out", f"cannot be created: {locked} is not writable"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(["demo", "--output", str(output)])
        assert exc.value.code == 2
        assert capsys.readouterr().err.strip().endswith(f"{str(output)!r} {why}")
    assert list(locked.iterdir()) == []


def test_run_demo_checks_its_arguments_before_creating_anything(tmp_path, no_sampling):
    out = tmp_path / "out"
    for name, value in [
        ("n_rows", 0),
        ("n_cols", 2),
        ("draws", -5),
        ("tune", -1),
        ("chains", 0),
        ("n_trajectories", 0),
        ("horizon", 0),
        ("random_seed", -1),
        ("draws", 2.5),
    ]:
        with pytest.raises(ValueError, match=f"^{name} must be an integer >= "):
            run_demo(out, **{name: value})
    for beta in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="^beta must be a finite number > 0"):
            run_demo(out, beta=beta)
    with pytest.raises(ValueError, match="^method must be one of"):
        run_demo(out, method="hmc")
    (tmp_path / "f").write_text("")
    with pytest.raises(NotADirectoryError, match="output_dir"):
        run_demo(tmp_path / "f" / "out")
    assert not out.exists()


def test_the_demo_samples_with_pymc_nuts_compiled_by_numba(tmp_path, monkeypatch):
    """A plain install's fast path (numba comes with pytensor), with defaults that converge
    on the 5x5 gridworld (2 chains of 500 draws did not)."""
    pytest.importorskip("numba")
    import pymc as pm

    seen = []

    def spy(**kwargs):
        seen.append(kwargs)
        raise _Stop

    monkeypatch.setattr(pm, "sample", spy)
    with pytest.raises(_Stop):
        main(["demo", "--no-progress", "--output", str(tmp_path / "out")])
    kwargs = seen[-1]
    assert "nuts_sampler" not in kwargs
    assert kwargs["compile_kwargs"] == {"mode": "NUMBA"}
    assert (kwargs["chains"], kwargs["draws"], kwargs["tune"]) == (4, 1000, 500)
    assert not (tmp_path / "out").exists()  # created only when there is something to write


@pytest.fixture
def fake_fit(monkeypatch):
    """inference.fit replaced by well-mixed draws and a log line as PyMC's sampler writes one."""
    import pymc_birl.inference as inference

    calls = []

    def fit(model, *, method, random_seed, progressbar, **options):
        calls.append({"method": method, **options})
        logging.getLogger("pymc.stats.convergence").error("ONE-LOG-LINE from the sampler")
        states = list(model.coords["state"])
        draws = np.random.default_rng(0).normal(size=(options["chains"], 500, len(states)))
        idata = az.from_dict(
            posterior={"reward": draws}, dims={"reward": ["state"]}, coords={"state": states}
        )
        idata.posterior.attrs["birl_fit_method"] = "nuts" if method == "auto" else method
        return idata

    monkeypatch.setattr(inference, "fit", fit)
    return calls


def test_each_log_line_is_printed_once_and_the_demo_says_how_long_it_took(
    tmp_path, capfd, monkeypatch, fake_fit
):
    # issue 22: the CLI's logging.basicConfig added a root handler on top of PyMC's own, so
    # every sampling line came twice, once as "ERROR:pymc.stats.convergence:..."
    monkeypatch.setattr(logging.root, "handlers", [])
    monkeypatch.setattr(logging.getLogger("pymc"), "handlers", [logging.StreamHandler(sys.stderr)])
    code = main(["demo", "--size", "3", "--no-progress", "--output", str(tmp_path)])
    assert code == 0
    captured = capfd.readouterr()
    both = captured.out + captured.err
    assert both.count("ONE-LOG-LINE") == 1
    assert "ERROR:pymc" not in both
    out = captured.out
    assert "PyMC's NUTS compiled by numba, 4 chains x 1000 draws after 500 tuning" in out
    assert f"Converged: r_hat < {RHAT_MAX} and bulk ESS > {ESS_MIN}" in out
    assert "Sampling took " in out and " s in all." in out
    assert fake_fit[-1] == {"method": "nuts", "draws": 1000, "tune": 500, "chains": 4, "cores": 1}


def test_the_sampler_can_be_chosen(tmp_path, capsys, fake_fit):
    main(["demo", "--size", "3", "--sampler", "nutpie", "--chains", "2", "--output", str(tmp_path)])
    assert fake_fit[-1] == {"method": "nutpie", "draws": 1000, "tune": 500, "chains": 2}
    assert "(nutpie, 2 chains" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--sampler", "hmc", "--output", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "argument --sampler: invalid choice: 'hmc'" in capsys.readouterr().err
