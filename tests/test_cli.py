"""The command line: `jaxmrac reproduce`."""

import pytest

from jaxmrac.cli import main


def test_cli_reproduces_figure_6(tmp_path, capsys):
    assert main(["reproduce", "--figure", "6", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig06_mu_bar_vs_kappa.png").stat().st_size > 10_000
    assert "87.5" in capsys.readouterr().out


def test_cli_a_run_of_some_figures_updates_the_folders_claims_report(tmp_path):
    # fig 6, then figs 7-8 into one folder: the report holds both, with the counts of the two
    # runs apart added up; running fig 6 again replaces its entries (nothing counted twice)
    import json

    docs = {}
    for fig in ("6", "7"):
        assert main(["reproduce", "--figure", fig, "--out", str(tmp_path / fig)]) == 0
        docs[fig] = json.loads((tmp_path / fig / "claims.json").read_text())
        assert main(["reproduce", "--figure", fig, "--out", str(tmp_path / "both")]) == 0
    both = json.loads((tmp_path / "both" / "claims.json").read_text())
    assert set(both["figures"]) == set(docs["6"]["figures"]) | set(docs["7"]["figures"])
    assert both["figures"]["6"] == dict(docs["6"]["figures"]["6"], carried_over=True)
    for k, v in both["summary"].items():
        if k != "line":
            assert v == docs["6"]["summary"][k] + docs["7"]["summary"][k], k
    assert main(["reproduce", "--figure", "6", "--out", str(tmp_path / "both")]) == 0
    again = json.loads((tmp_path / "both" / "claims.json").read_text())
    assert again["summary"] == both["summary"] and set(again["figures"]) == set(both["figures"])
    assert again["summary"]["line"] in (tmp_path / "both" / "claims.md").read_text()
    assert again["figures"]["7"]["carried_over"] and "carried_over" not in again["figures"]["6"]
    # a report this jaxmrac cannot read is replaced, with a warning, not a traceback
    bad = dict(again, figures={"7": dict(again["figures"]["7"], claims=[{"status": "partial"}])})
    (tmp_path / "both" / "claims.json").write_text(json.dumps(bad))
    with pytest.warns(RuntimeWarning, match="is not a claims report this jaxmrac can read"):
        assert main(["reproduce", "--figure", "6", "--out", str(tmp_path / "both")]) == 0
    new = json.loads((tmp_path / "both" / "claims.json").read_text())
    assert set(new["figures"]) == {"6"} and new["summary"] == docs["6"]["summary"]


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


def test_cli_lists_captions_not_module_paths(capsys):
    assert main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 30 + 2 and out[0].startswith("figure 6: Limit μ̄")
    assert not any("jaxmrac." in line or ":reproduce" in line for line in out)


def test_cli_writes_the_claims_report_and_the_chosen_format(tmp_path, capsys):
    import json

    args = ["reproduce", "--figure", "6", "--out", str(tmp_path), "--format", "svg,pdf"]
    assert main([*args, "--dpi", "100"]) == 0
    assert (tmp_path / "fig06_mu_bar_vs_kappa.svg").read_bytes().startswith(b"<?xml")
    assert (tmp_path / "fig06_mu_bar_vs_kappa.pdf").read_bytes().startswith(b"%PDF")
    assert not (tmp_path / "fig06_mu_bar_vs_kappa.png").exists()
    doc = json.loads((tmp_path / "claims.json").read_text())
    assert doc["figures"]["6"]["statuses"] == ["reproduces"]
    assert doc["figures"]["6"]["files"] == [
        "fig06_mu_bar_vs_kappa.svg",
        "fig06_mu_bar_vs_kappa.pdf",
    ]
    assert "### Fig. 6: Limit" in (tmp_path / "claims.md").read_text()
    assert "1 of 2 thesis claims reproduce as printed" in capsys.readouterr().out
    for bad in (["--dpi", "0"], ["--dpi", "100000"], ["--dpi", "2.5"]):
        with pytest.raises(SystemExit) as exit:  # argparse's usage error, before any work
            main([*args, *bad])
        err = capsys.readouterr().err
        assert exit.value.code == 2 and "argument --dpi: give a resolution in [1, 2400]" in err
    with pytest.raises(SystemExit) as exit:  # (also beside --list, which writes no figure)
        main(["reproduce", "--list", "--dpi", "-1"])
    assert exit.value.code == 2 and "(got '-1')" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit:
        main([*args[:-1], "png,jpg"])
    assert exit.value.code == 2 and "format must be one of" in capsys.readouterr().err


def test_python_dash_m_runs_the_command_line():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "jaxmrac", "--help"], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: jaxmrac") and "reproduce" in out.stdout
