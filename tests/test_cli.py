import pytest

from pymc_birl.cli import main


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
