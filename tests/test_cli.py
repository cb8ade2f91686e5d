"""The command line: `jaxmrac reproduce`."""

from jaxmrac.cli import main


def test_cli_reproduces_figure_6(tmp_path, capsys):
    assert main(["reproduce", "--figure", "6", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig06_mu_bar_vs_kappa.png").stat().st_size > 10_000
    assert "87.5" in capsys.readouterr().out


def test_cli_unknown_figure_is_a_clear_error(tmp_path, capsys):
    assert main(["reproduce", "--figure", "99", "--out", str(tmp_path)]) == 2
    assert "no reproduction for figure [99]" in capsys.readouterr().err
