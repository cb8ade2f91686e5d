"""The command line: `jaxmrac reproduce`."""

import pytest

from jaxmrac.cli import main


def test_cli_reproduces_figure_6(tmp_path, capsys):
    assert main(["reproduce", "--figure", "6", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig06_mu_bar_vs_kappa.png").stat().st_size > 10_000
    assert "87.5" in capsys.readouterr().out


def test_cli_unknown_figure_is_a_clear_error(tmp_path, capsys):
    assert main(["reproduce", "--figure", "99", "--out", str(tmp_path)]) == 2
    assert "no reproduction for figure [99]" in capsys.readouterr().err


def test_cli_out_is_checked_before_any_simulation(tmp_path, capsys, monkeypatch):
    """A file, an impossible folder (under a file, or under /proc, where not even root may
    create one) and a folder nobody may write into (/proc itself): one line, exit code 2, and
    no reproduction started (the figure loader would fail the test if it were reached)."""
    import jaxmrac.figures as figures

    monkeypatch.setattr(figures, "load", lambda target: pytest.fail("a reproduction ran"))
    a_file = tmp_path / "figs.png"
    a_file.write_text("not a folder")
    cases = {
        str(a_file): "is a file, not a folder",
        str(a_file / "sub"): "cannot create the folder",
        "/proc/jaxmrac-figures": "cannot create the folder",
        "/proc": "cannot write into the folder",
    }
    for out, message in cases.items():
        assert main(["reproduce", "--figure", "9", "--out", out]) == 2, out
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
