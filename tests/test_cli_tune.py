"""The command line: `jaxmrac tune` and `jaxmrac mubar` end to end on tiny settings, their
errors, and `jaxmrac --help`."""

import json

import numpy as np
import pytest

import jaxmrac as jm
from jaxmrac.cli import main


def test_cli_tune_writes_history_report_and_curves(tmp_path, capsys):
    out = tmp_path / "tuned"
    argv = ["tune", "wing_rock", "--set", "mu=85.0", "--params", "kappa,gamma,mu",
            "--sample", "delta_gain=uniform(0.8, 1.2)", "--n-train", "2", "--n-validation", "2",
            "--steps", "2", "--t-final", "1", "--out", str(out), "--no-progress", "--no-cache"]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((out / "tuning.json").read_text())
    # kappa: the observer speed-up, tuned through the wing rock's design of L(kappa)
    assert doc["settings"]["names"] == ["kappa", "gamma", "mu"] and doc["settings"]["steps"] == 2
    s = doc["settings"]  # mu stays below the mu_bar of the tuned observer, which is reported
    assert s["mu_bar_tuned"] != s["mu_bar"] and doc["values"]["mu"] < s["mu_bar_tuned"]
    assert len(doc["history"]["cost"]) == 2
    # the point the last update reached, after the history's last step, is in the JSON; where
    # it is the returned point, its values are the tuned ones
    last = s["last_point"]
    assert last["step"] == 2 and np.isfinite(last["cost"])
    if s["kept_step"] == 2:
        assert last["values"] == doc["values"]
    assert set(doc["report"]) == {"initial", "tuned"}
    assert doc["values"]["kappa"] == doc["report"]["tuned"]["values"]["kappa"] != 8.0
    # the parameters rebuild the tuned loop from the scenario: kappa set L = [2.09762 k, 2 k^2]
    assert set(doc["parameters"]) == {"L", "gamma", "mu"}
    k = doc["values"]["kappa"]
    tuned = jm.scenarios.wing_rock(**doc["scenario_kwargs"]).replace(**doc["parameters"])
    np.testing.assert_allclose(np.ravel(tuned.observer.L), [2.09762 * k, 2 * k * k], rtol=1e-5)
    assert float(tuned.adaptive.mu) == doc["values"]["mu"]
    assert (out / "tuning_curves.png").stat().st_size > 5_000
    assert "held-out" in capsys.readouterr().out


def test_cli_bare_words_are_strings_and_expressions_are_refused():
    from jaxmrac.cli import pairs

    got = pairs(["basis=observer-states", "model=9-state", "aggregate=cvar", "x=1e-3", "q='a b'"])
    assert got == dict(basis="observer-states", model="9-state", aggregate="cvar", x=1e-3,
                       q="a b")  # fmt: skip
    for bad in ("2-1", "1e5e", "a b", "x+y"):
        with pytest.raises(ValueError, match="is not a Python literal .*: --set \"v='...'\""):
            pairs([f"v={bad}"])
    for bad in ("off", "Yes", "-inf"):  # (a flag or a number meant: not silently a string)
        with pytest.raises(ValueError, match="is ambiguous"):
            pairs([f"v={bad}"])


def test_cli_tune_errors_are_one_line(tmp_path, capsys):
    base = ["tune", "wing_rock", "--t-final", "1", "--out", str(tmp_path), "--no-cache"]
    for extra, message in (
        (["--params", "gama"], "unknown parameter"),
        (["--cost", "aggregate='median'"], "aggregate"),
        (["--set", "mu"], "KEY=VALUE"),
        (["--steps", "0"], "--steps must be at least 1"),
        (["--n-train", "0"], "--n-train must be at least 1"),
        (["--cost", "foo=1"], "--cost foo: not a field of jaxmrac.tuning.Cost; it has tracking"),
        (["--n-validation", "-1"], "--n-validation must be at least 0"),
        (["--cost", "rate=0.01.2"], "not a Python literal"),
        (["--set", "adaptive=false"], "'false' is ambiguous"),  # not the string 'false
        (["--lr", "nan"], "--lr must be a finite number > 0"),
        (["--params", ","], "--params must name at least one parameter"),
        (["--cost", "t0=5"], "--cost t0=5 must be below the horizon --t-final 1"),
        (["--set", "foo=1"], "wing_rock has no keyword 'foo'; it takes uncertainty"),
        (["--sample", "d0=uniform(0.8)"], "uniform takes (low, high)"),
        (["--sample", "d0=uniform(0.8, 1.2)", "--sample", "d0=uniform(1, 2)"], "given twice"),
        (["--cost", "rate=0.1", "--cost", "rate=0.2"], "--cost rate is given twice"),
        (
            ["--sample", "d0=grid([1.0, 1.1])", "--n-train", "2"],  # (Python: validation=0)
            "or --n-validation 0",
        ),
        (
            ["--sample", "d0=grid([1.0, 1.1])", "--n-validation", "0"],
            "--n-train 32 but the grid names ['d0'] make a full factorial of 2 runs: give "
            "--n-train 2",
        ),
    ):
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    a_file = tmp_path / "f.txt"
    a_file.write_text("x")
    assert main(["tune", "wing_rock", "--out", str(a_file)]) == 2
    assert "is a file" in capsys.readouterr().err
    # a new --out folder (and the parents made for it) is not left behind by a bad argument
    new = tmp_path / "new" / "out"
    assert main(["tune", "wing_rock", "--params", "gama", "--out", str(new), "--no-cache"]) == 2
    assert "unknown parameter" in capsys.readouterr().err and not (tmp_path / "new").exists()


def test_cli_tune_without_samples_keeps_the_order_of_the_names(tmp_path, capsys):
    # no --sample and no noise: the held-out runs are the training runs (a warning), and the
    # report's batch has no samples or keys to say its size; a bare word is a string
    out = tmp_path / "t"
    argv = ["tune", "wing_rock", "--params", "mu,gamma", "--n-train", "2", "--steps", "1",
            "--t-final", "0.5", "--cost", "aggregate=cvar", "--out", str(out), "--no-progress",
            "--no-cache"]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((out / "tuning.json").read_text())
    assert list(doc["values"]) == ["mu", "gamma"] and doc["report"]["tuned"]["n"] == 2
    assert doc["settings"]["layout"] in ("trailing", "vmap")  # the one used, not "auto"
    assert doc["settings"]["cost"]["aggregate"] == "cvar"
    assert "tuned mu, gamma" in capsys.readouterr().out


def test_cli_mubar_prints_the_designs_limit(capsys):
    # the wing rock at kappa = 8: 87.57 (thesis 87.59), docs/wing_rock.md
    assert main(["mubar", "wing_rock"]) == 0
    out = capsys.readouterr().out
    assert "mu_bar = 87.568" in out and "mu = 70 is below it" in out
    assert main(["mubar", "wing_rock", "--set", "kappa"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    for extra, message in ((["--set", "adaptive=False"], "no adaptive element"),
                           (["--set", "M=1e999"], "M must be finite")):  # fmt: skip
        assert main(["mubar", "wing_rock", *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    # the filtered law (3.2) filters the same output error M (y - C x_hat): the same mu_bar
    outs = []
    for extra in ([], ["--set", "filtered=True"]):
        assert main(["mubar", "spacecraft", "--set", "chapter=4", *extra]) == 0
        outs.append(capsys.readouterr().out)
    assert outs[0] == outs[1] and "mu_bar = " in outs[0]


def test_cli_help_lists_every_command(capsys):
    import pytest

    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for cmd in ("reproduce", "mubar", "montecarlo", "tune", "bench"):
        assert f"- jaxmrac {cmd}" in out  # the command list, one per line, as written
    assert "``" not in out
