"""`jaxmrac bench` and `python -m benchmarks`: the command line, the README table and the JSON
file, with hand-made numbers (no benchmark runs here, and no timing is asserted)."""

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxmrac import _cli_bench
from jaxmrac.cli import main

ROOT = Path(__file__).parent.parent
sys.path.insert(0, str(ROOT))  # `benchmarks` is a folder of the checkout, not installed
from benchmarks import suite  # noqa: E402


def test_bench_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--quick" in out and "--json" in out


def test_top_level_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    commands = ["reproduce", "montecarlo", "tune", "bench"]
    if importlib.util.find_spec("jaxmrac._cli_mubar") is not None:
        commands.append("mubar")
    for command in commands:
        assert command in out, command


def test_bench_runs_python_m_benchmarks_in_the_checkout(monkeypatch, tmp_path):
    calls = []

    class Done:
        returncode = 0

    monkeypatch.setattr(
        _cli_bench.subprocess, "run", lambda cmd, **kw: calls.append((cmd, kw)) or Done()
    )
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--quick", "--json", "out/b.json"]) == 0
    ((cmd, kw),) = calls
    assert cmd == [
        sys.executable,
        "-m",
        "benchmarks",
        "--quick",
        "--json",
        str(tmp_path / "out/b.json"),
    ]
    assert Path(kw["cwd"]) == ROOT.resolve()
    assert str(ROOT.resolve()) in kw["env"]["PYTHONPATH"]


def test_bench_without_the_benchmarks_folder_is_a_one_line_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(_cli_bench, "checkout", lambda: tmp_path)  # as from a wheel
    monkeypatch.setattr(_cli_bench.subprocess, "run", lambda *a, **k: pytest.fail("it ran"))
    assert main(["bench"]) == 2
    err = capsys.readouterr().err
    assert "no benchmarks/ folder" in err and err.count("\n") == 1


def test_bench_checks_its_json_path_before_running(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(_cli_bench.subprocess, "run", lambda *a, **k: pytest.fail("it ran"))
    (tmp_path / "f").write_text("x")
    for bad, message in ((tmp_path, "is a folder"), (tmp_path / "f" / "b.json", "is a file")):
        assert main(["bench", "--json", str(bad)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def _results():
    """A small hand-made results file, in the layout `python -m benchmarks` writes."""
    rows = []
    for n, ns64, ns32, numpy_ns, numba_ns in ((1, 3000.0, 3100.0, 1.2e5, 800.0),
                                              (8192, 10.0, 4.5, 200.0, 100.0)):  # fmt: skip
        for impl, dtype, ns in (("jaxmrac", "float64", ns64), ("jaxmrac", "float32", ns32),
                                ("numpy", "float64", numpy_ns),
                                ("numba_1_thread", "float64", numba_ns)):  # fmt: skip
            rows.append(dict(runs=n, implementation=impl, dtype=dtype, ns_per_run_step=ns,
                             compile_s=1.5) if impl == "jaxmrac" else
                        dict(runs=n, implementation=impl, dtype=dtype, ns_per_run_step=ns))  # fmt: skip
    res = dict(
        schema=suite.SCHEMA,
        mode="quick",
        date_utc="2026-01-02T03:04:05+00:00",
        machine=dict(cpu_count=2, cpu_model="Test CPU", jax="0.0.1", device_count=2, backend="cpu"),
        wing_rock=dict(
            t_final_s=30.0,
            dt_s=0.005,
            steps=6000,
            batches=rows,
            single_run=[dict(save=True, ms_per_run_best=0.93, compile_s=1.8)],
        ),  # fmt: skip
        spacecraft=dict(
            rows=[
                dict(
                    system="wing rock",
                    layout="trailing",
                    runs=256,
                    t_final_s=60.0,
                    ns_per_run_step=11.0,
                    compile_s=2.0,
                ),
                dict(
                    system="spacecraft",
                    layout="trailing",
                    runs=256,
                    t_final_s=60.0,
                    ns_per_run_step=109.0,
                    compile_s=8.0,
                ),
            ],
            spacecraft_over_wing_rock=9.9,
        ),  # fmt: skip
        montecarlo=dict(
            rows=[
                dict(runs=100000, call="first", wall_s=10.8, runs_per_s=9259.0),
                dict(runs=100000, call="second", wall_s=8.3, runs_per_s=12048.0),
            ]
        ),  # fmt: skip
        gradient=dict(
            rows=[
                dict(
                    case="wing rock",
                    mode="forward",
                    layout="trailing",
                    steps=1000,
                    forward_ms=6.0,
                    gradient_ms=39.0,
                    gradient_over_forward=6.5,
                    compile_gradient_s=3.8,
                ),
                dict(
                    case="wing rock",
                    mode="reverse",
                    layout="trailing",
                    steps=1000,
                    forward_ms=5.0,
                    gradient_ms=100.0,
                    gradient_over_forward=20.0,
                    compile_gradient_s=8.0,
                ),
                dict(
                    case="wing rock",
                    mode="forward",
                    layout="vmap",
                    steps=1000,
                    forward_ms=20.0,
                    gradient_ms=80.0,
                    gradient_over_forward=4.0,
                    compile_gradient_s=3.0,
                ),
            ]
        ),  # fmt: skip
        spacecraft_numba=dict(
            runs=10000,
            t_final=60.0,
            jaxmrac_over_numba_2_threads=2.5,
            rows=[
                dict(name="Numba, 1 thread", ns_per_run_step=450.0),
                dict(name="Numba, 2 threads", ns_per_run_step=250.0),
                dict(name="jaxmrac simulate_batch (2 devices)", ns_per_run_step=100.0),
            ],
        ),
        memory=dict(peak_rss_mib_after={"wing_rock": 700.0, "baselines": 1500.0}),
    )
    return suite.finalize(res)


def test_readme_table_is_written_between_the_markers(tmp_path):
    readme = tmp_path / "README.md"
    shutil.copy(ROOT / "README.md", readme)  # a copy: the real README is not touched
    before = readme.read_text()
    assert before.count(suite.START) == 1 and before.count(suite.END) == 1
    src = tmp_path / "bench.json"
    suite.write_json(_results(), src)
    for _ in range(2):  # the markers stay: it can be rerun
        code = suite.main(["--readme", "--from", str(src), "--readme-file", str(readme)])
        assert code == 0
    after = readme.read_text()
    head, rest = after.split(suite.START)
    table, tail = rest.split(suite.END)
    assert head == before.split(suite.START)[0] and tail == before.split(suite.END)[1]
    assert "| jaxmrac `simulate_batch`, float64 | 3,000 | 10.0 |" in table
    assert "| speed-up of jaxmrac float64 over the NumPy loop | 40× | 20× |" in table
    assert "109 ns per run-step (9.9× the wing rock's" in table
    assert "12,048 runs/s warm" in table
    assert ("jaxmrac 100 ns, Numba 1 / 2 threads 450 ns / 250 ns per run-step: 2.50× faster "
            "than Numba on 2 threads (issue 12 asks ≥ 3×)") in table  # fmt: skip
    # each layout's ratio, and the fastest gradient over its own forward pass (39 / 6, not
    # over another row's 5 ms)
    assert (
        "forward mode 6.5 (trailing), 4 (vmap); reverse mode 20 (trailing); fastest gradient "
        "39 ms (forward, trailing), 6.5× its forward pass of 6 ms" in table
    )
    assert "`python -m benchmarks --quick`" in table and "Test CPU" in table


def test_the_readmes_performance_table_is_generated_from_docs_bench_json(tmp_path):
    # the table in README.md is what `--readme --from docs/bench.json` writes: the results
    # file behind every number in it is committed beside the docs
    readme = tmp_path / "README.md"
    shutil.copy(ROOT / "README.md", readme)
    src = ROOT / "docs" / "bench.json"
    assert suite.main(["--readme", "--from", str(src), "--readme-file", str(readme)]) == 0
    assert readme.read_text() == (ROOT / "README.md").read_text()


def test_readme_without_markers_is_an_error(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# no markers\n")
    src = suite.write_json(_results(), tmp_path / "bench.json")
    assert suite.main(["--readme", "--from", str(src), "--readme-file", str(readme)]) == 2
    assert "perf-table:start" in capsys.readouterr().err
    assert readme.read_text() == "# no markers\n"


def test_json_is_plain_numbers_with_the_expected_keys(tmp_path):
    """The run loop with stand-in sections (numpy numbers, a NaN, one failing section): valid
    JSON, the machine, per-section memory and wall time, the failure recorded."""

    def wing_rock(plan, ctx, results):
        rows = [dict(runs=n, implementation=impl, dtype="float64", ns_per_run_step=np.float64(ns),
                     compile_s=np.float32(1.0)) for n, impl, ns in
                ((64, "jaxmrac", 50.0), (64, "numpy", 1700.0))]  # fmt: skip
        results["wing_rock"] = dict(t_final_s=30.0, batches=rows, single_run=[], checks=[])

    def montecarlo(plan, ctx, results):
        return dict(rows=[dict(runs=np.int64(100), call="first", wall_s=1.0, runs_per_s=100.0,
                               ns_per_run_step=float("nan"))])  # fmt: skip

    def broken(plan, ctx, results):
        raise RuntimeError("no such device")

    res = suite.run(suite.PLANS["quick"], [("montecarlo", montecarlo), ("wing_rock", wing_rock),
                                           ("gradient", broken)], log=lambda *a, **k: None)  # fmt: skip
    data = json.loads(suite.write_json(res, tmp_path / "sub" / "bench.json").read_text())
    for key in ("schema", "mode", "date_utc", "machine", "memory", "compile_s", "section_wall_s",
                "errors", "wall_s_total", "wing_rock", "montecarlo"):  # fmt: skip
        assert key in data, key
    assert data["mode"] == "quick"
    for key in ("cpu_count", "jax", "devices", "device_count", "backend"):
        assert key in data["machine"], key
    assert isinstance(data["machine"]["cpu_count"], int) and data["machine"]["devices"]
    assert data["memory"]["peak_rss_mib"] > 0 and "ru_maxrss" in data["memory"]["method"]
    assert set(data["memory"]["peak_rss_mib_after"]) == {"montecarlo", "wing_rock", "gradient"}
    assert data["errors"] == {"gradient": "RuntimeError: no such device"}
    jax_row = next(r for r in data["wing_rock"]["batches"] if r["implementation"] == "jaxmrac")
    assert jax_row["ns_per_run_step"] == 50.0 and jax_row["speedup_vs_numpy"] == 34.0
    assert data["compile_s"] == {"wing_rock_float64_n64_s": 1.0}
    assert data["montecarlo"]["rows"][0]["ns_per_run_step"] is None  # NaN: not valid JSON
    assert isinstance(data["montecarlo"]["rows"][0]["runs"], int)


def test_jaxmrac_bench_runs_end_to_end_on_one_real_section(tmp_path):
    # `jaxmrac bench` as a user runs it (a process of its own, `python -m benchmarks` under
    # it), every section but the 45-state mu_bar left out: a real measurement, its JSON, and
    # the mu_bar it timed equal to jaxmrac.design.mu_bar of the same system computed here
    import subprocess

    import jaxmrac as jm
    from benchmarks import bench_mu_bar

    out = tmp_path / "bench.json"
    skip = [a for n, _ in suite.SECTIONS if n != "mu_bar" for a in ("--skip", n)]
    p = subprocess.run([sys.executable, "-m", "jaxmrac.cli", "bench", "--quick", *skip, "--json",
                        str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert doc["errors"] == {} and doc["mode"] == "quick"
    m = doc["mu_bar"]
    assert m["states"] == 45 and 0 < m["ms_per_call_best"] <= m["ms_per_call_median"]
    Ae, B, Ce, Q0 = bench_mu_bar.make_system(m["states"], m["inputs"], m["seed"])
    assert m["mu_bar"] == pytest.approx(jm.design.mu_bar(Ae, B, Ce, Q0), rel=1e-12)
    assert "mu_bar" in p.stdout
