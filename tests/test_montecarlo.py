"""Monte Carlo studies (`jaxmrac.montecarlo`): samplers against their definitions, a study
against `simulate_batch` with the same values and keys, chunking, the store (resume, refusal,
a SIGKILL mid-way), summaries against closed forms, and bad input."""

import json
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmrac as jm
from jaxmrac import montecarlo as mc
from jaxmrac.montecarlo import _store
from jaxmrac.sim._batch import BatchRunner

T = 3.0


@pytest.fixture(scope="module")
def wr():
    return jm.scenarios.wing_rock(mu=85.0)


SAMPLES = {"d0": mc.uniform(0.7, 1.3), "gamma": mc.loguniform(200.0, 2000.0)}


# ------------------------------------------------------------------------------ samplers


def test_samplers_are_seeded_per_name_and_within_their_definitions():
    import scipy.stats

    rng = lambda name: mc._samplers.name_rng(7, name)  # noqa: E731
    u = mc.uniform([0.5, 1.0, 2.0], 3.0).draw(4000, (3,), rng("Lambda"))
    assert u.shape == (4000, 3) and np.all(u >= [0.5, 1.0, 2.0]) and np.all(u <= 3.0)
    np.testing.assert_array_equal(u, mc.uniform([0.5, 1.0, 2.0], 3.0).draw(4000, (3,),
                                                                         rng("Lambda")))  # fmt: skip
    assert not np.array_equal(u, mc.uniform([0.5, 1.0, 2.0], 3.0).draw(4000, (3,), rng("x")))
    lg = mc.loguniform(1.0, 100.0).draw(20000, (), rng("g"))
    assert abs(np.mean(np.log10(lg)) - 1.0) < 0.02  # uniform in log10 over [0, 2]
    tn = mc.truncnormal(1.0, 0.5, 0.2, 1.5).draw(20000, (), rng("t"))
    assert tn.min() >= 0.2 and tn.max() <= 1.5

    want = scipy.stats.truncnorm.mean((0.2 - 1) / 0.5, (1.5 - 1) / 0.5, loc=1.0, scale=0.5)
    assert abs(tn.mean() - want) < 0.01
    nm = mc.normal(2.0, 3.0).draw(20000, (), rng("n"))
    assert abs(nm.mean() - 2.0) < 0.1 and abs(nm.std() - 3.0) < 0.1
    # the distributions themselves (Kolmogorov–Smirnov against SciPy's; p < 1e-6 would be a
    # wrong distribution, not bad luck, at these sizes), and the entries of a vector drawn
    # independently of each other
    ks = scipy.stats.kstest
    for j, lo in enumerate((0.5, 1.0, 2.0)):
        assert ks(u[:, j], "uniform", args=(lo, 3.0 - lo)).pvalue > 1e-6, j
    c = np.corrcoef(u.T)
    assert np.max(np.abs(c - np.eye(3))) < 5.0 / np.sqrt(4000)
    assert ks(np.log10(lg), "uniform", args=(0.0, 2.0)).pvalue > 1e-6
    assert ks(nm, "norm", args=(2.0, 3.0)).pvalue > 1e-6
    a, b = (0.2 - 1) / 0.5, (1.5 - 1) / 0.5
    assert ks(tn, "truncnorm", args=(a, b, 1.0, 0.5)).pvalue > 1e-6
    # Latin hypercube: each of n strata of each entry holds exactly one run
    lh = mc.latin_hypercube(0.0, 1.0).draw(50, (2,), rng("l"))
    for j in range(2):
        assert sorted(np.floor(lh[:, j] * 50).astype(int).tolist()) == list(range(50))
    sb = mc.sobol([0.0, 10.0], [1.0, 20.0]).draw(64, (2,), rng("s"))
    assert np.all(sb[:, 0] < 1) and np.all((sb[:, 1] >= 10) & (sb[:, 1] < 20))
    for j, lo in enumerate((0.0, 10.0)):  # balanced: 64 points put 8 in each eighth
        w = (1.0, 10.0)[j]
        assert np.all(np.bincount(((sb[:, j] - lo) / w * 8).astype(int), minlength=8) == 8)


def test_grids_make_a_full_factorial_and_adding_a_name_leaves_the_others(wr):
    mus, ds = [60.0, 80.0, 100.0], [0.8, 1.2]
    vals, n = mc._study.draw(wr, {"mu": mc.grid(mus), "d0": mc.grid(ds)}, None, 0)
    assert n == 6
    assert vals["mu"].tolist() == [60, 60, 80, 80, 100, 100]  # first name slowest
    assert vals["d0"].tolist() == [0.8, 1.2] * 3
    a, _ = mc._study.draw(wr, {"d0": mc.uniform(0.5, 1.5)}, 10, 3)
    b, _ = mc._study.draw(wr, {"d0": mc.uniform(0.5, 1.5), "gamma": mc.uniform(1, 2)}, 10, 3)
    np.testing.assert_array_equal(a["d0"], b["d0"])


def test_grid_takes_inf_where_the_name_allows_it(wr):
    # mu = inf switches the mu-term off (mu's range allows it): a grid may hold it, and the
    # run equals simulate at mu = inf; NaN is refused, and so is inf where the range is finite
    st = mc.run(wr, {"mu": mc.grid([85.0, np.inf])}, 0.5, progress=False)
    ise = st.to_xarray()["ise"].values
    assert ise[1] == pytest.approx(float(jm.simulate(wr.replace(mu=np.inf), 0.5).metrics.ise))
    with pytest.raises(ValueError, match="grid values must not be NaN"):
        mc.grid([1.0, np.nan])
    with pytest.raises(ValueError, match=r"samples\['gamma'\] must be a finite number"):
        mc.run(wr, {"gamma": mc.grid([1.0, np.inf])}, 0.5, progress=False)


# ------------------------------------------------------------------------------ running


def test_study_equals_simulate_batch_with_the_same_values_and_keys(wr):
    study = mc.run(wr, SAMPLES, T, n=40, seed=5, chunk_size=16, progress=False)
    vals = study.samples
    make = lambda p: wr.replace(d0=p["d0"], gamma=p["gamma"])  # noqa: E731
    res = jm.simulate_batch(make, T, mc.run_keys(5, 40),
                            params={k: jnp.asarray(v) for k, v in vals.items()})  # fmt: skip
    # (chunks of 16 and one batch of 40 are different compiled programs: equal to round-off)
    for k in ("ise", "max_abs_error", "max_abs_u", "control_rate_rms", "t_diverged"):
        np.testing.assert_allclose(study.metrics[k], np.asarray(res.metrics[k]), rtol=1e-13,
                                   atol=0, err_msg=k)  # fmt: skip
    np.testing.assert_array_equal(study.metrics["status"], np.asarray(res.metrics.status))
    # the chunking does not change a run (per-run keys, padded chunks)
    other = mc.run(wr, SAMPLES, T, n=40, seed=5, chunk_size=40, progress=False)
    for k in study.metrics:
        np.testing.assert_allclose(study.metrics[k], other.metrics[k], rtol=1e-13, atol=0,
                                   err_msg=k)  # fmt: skip
    # the function form gives the same numbers
    fn = mc.run(make, {k: vals[k] for k in vals}, T, seed=5, chunk_size=16, progress=False)
    np.testing.assert_array_equal(fn.metrics["ise"], study.metrics["ise"])


def test_a_noisy_study_gives_run_i_the_documented_key_whatever_the_chunks():
    # sensor noise makes each run read its key: run i of a study must be `simulate` with
    # fold_in(key(seed), i) (built here by hand, not with `run_keys`), in chunks of any size
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    t, n, seed = 1.0, 12, 3
    a = mc.run(noisy, {"d0": mc.uniform(0.8, 1.2)}, t, n=n, seed=seed, chunk_size=5,
               progress=False)  # fmt: skip
    b = mc.run(noisy, {"d0": mc.uniform(0.8, 1.2)}, t, n=n, seed=seed, chunk_size=n,
               progress=False)  # fmt: skip
    for k in a.metrics:
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=1e-13, atol=0, err_msg=k)
    for i in (0, 6, 11):  # (in the first, second and last chunk of 5)
        key = jax.random.fold_in(jax.random.key(seed), i)
        one = jm.simulate(noisy.replace(d0=a.samples["d0"][i]), t, key, save=False)
        assert a.metrics["ise"][i] == pytest.approx(float(one.metrics.ise), rel=1e-12)
    # the same sample under another run's key gives another run: the noise is per run
    key5 = jax.random.fold_in(jax.random.key(seed), 5)
    other = jm.simulate(noisy.replace(d0=a.samples["d0"][0]), t, key5, save=False)
    assert abs(float(other.metrics.ise) - a.metrics["ise"][0]) > 1e-9 * a.metrics["ise"][0]


def test_user_metrics_and_tables(wr):
    hp = jm.sim.metrics.MaxAbs("u_ad")
    study = mc.run(wr, {"Lambda": mc.uniform(0.6, 1.4)}, T, n=12, metrics={"uad": hp},
                   progress=False)  # fmt: skip
    assert study.metrics["uad"].shape == (12,) and np.all(study.metrics["uad"] > 0)
    ds = study.to_xarray()
    assert ds.sizes["run"] == 12 and set(mc.METRICS) <= set(ds.data_vars)
    assert json.loads(ds.attrs["jaxmrac_study"])["n"] == 12
    assert (ds.attrs["n"], ds.attrs["seed"], ds.attrs["t_final"]) == (12, 0, T)  # plain too
    assert "uniform" in ds.attrs["sampler_Lambda"]
    df = study.to_pandas()
    assert len(df) == 12 and set(df["status"]) <= {s.name for s in jm.sim.Status}
    # both tables hold the study's own numbers, row i for run i
    for k in (*mc.METRICS, "uad"):
        if k != "status":
            np.testing.assert_array_equal(ds[k].values, study.metrics[k], err_msg=k)
            np.testing.assert_array_equal(df[k].to_numpy(), study.metrics[k], err_msg=k)
    np.testing.assert_array_equal(ds["status"].values, study.metrics["status"])
    assert df["status"].tolist() == [jm.sim.Status(int(c)).name for c in study.metrics["status"]]
    np.testing.assert_array_equal(ds["Lambda"].values, study.samples["Lambda"])
    np.testing.assert_array_equal(df["Lambda"].to_numpy(), study.samples["Lambda"])


def test_summary_against_closed_forms(wr):
    study = mc.run(wr, {"d0": mc.uniform(0.5, 1.5)}, 8.0, n=60, seed=1, progress=False)
    s = study.summary(quantiles=(0.5,))
    assert study.summary(quantiles=(q for q in (0.5,))).quantiles == s.quantiles  # (a generator)
    st = study.metrics["status"]
    k = int(np.sum(st != 0))
    assert 0 < k < 60  # some runs stop (d0 far below 1), some do not
    assert s.stopped["any"][0] == k
    # Wilson: against the closed form of the 95 % score interval
    z = 1.959964
    p = k / 60
    c = (p + z * z / 120) / (1 + z * z / 60)
    h = z * math.sqrt(p * (1 - p) / 60 + z * z / (4 * 3600)) / (1 + z * z / 60)
    assert s.stopped["any"][2] == pytest.approx((c - h, c + h), rel=1e-12)
    assert mc.wilson(0, 10)[1] == pytest.approx(z * z / (10 + z * z), rel=1e-6)
    # the quantiles see the bounded runs only
    ok = st == 0
    assert s.quantiles["ise"][0.5] == pytest.approx(np.median(study.metrics["ise"][ok]))
    assert all(study.metrics["status"][i] == 0 for i, _, _ in s.worst)
    # the worst bounded runs: the largest ISE of the bounded runs, largest first
    ise = study.metrics["ise"]
    want = np.argsort(-np.where(ok, ise, -np.inf), kind="stable")[:5]
    assert [i for i, *_ in s.worst] == want.tolist()
    assert [v for _, v, _ in s.worst] == ise[want].tolist()
    assert s.worst[0][2] == {"d0": float(study.samples["d0"][want[0]])}
    # each cause counted apart, the causes adding up to "any"
    for c in jm.sim.Status:
        if c != jm.sim.Status.ok:
            assert s.stopped[c.name][0] == int(np.sum(st == int(c))), c.name
    assert sum(v[0] for c, v in s.stopped.items() if c != "any") == k
    # the default levels 5, 50, 95 %, NumPy's linear quantiles of the bounded runs
    d = study.summary()
    for q in (0.05, 0.5, 0.95):
        for name in ("ise", "max_abs_u"):
            assert d.quantiles[name][q] == pytest.approx(np.quantile(study.metrics[name][ok], q))
    assert "stopped (any)" in str(s)
    # the stopped runs that stopped first, with their cause, time and samples
    t_div = np.where(st != 0, study.metrics["t_diverged"], np.inf)
    got = s.earliest_stopped  # (worst=5: as many)
    assert [i for i, *_ in got] == np.argsort(t_div, kind="stable")[: min(k, 5)].tolist()
    i, cause, t, samp = got[0]
    assert cause == jm.sim.Status(int(st[i])).name and t == study.metrics["t_diverged"][i]
    assert samp == {"d0": float(study.samples["d0"][i])}
    assert f"run {i}: {cause} at t = " in str(s)
    for by in ("status", "t_diverged"):
        with pytest.raises(ValueError, match=f"by='{by}' does not rank bounded runs"):
            study.summary(by=by)


# ------------------------------------------------------------------------------ the store


def test_store_resumes_refuses_another_study_and_reads_back(wr, tmp_path):
    path = tmp_path / "study"
    seen = []
    a = mc.run(wr, SAMPLES, T, n=40, chunk_size=16, store=path, progress=False,
               on_chunk=lambda c, lo, hi: seen.append(c))  # fmt: skip
    assert seen == [0, 1, 2]
    again = []
    b = mc.run(wr, SAMPLES, T, n=40, chunk_size=16, store=path, progress=False,
               on_chunk=lambda c, lo, hi: again.append(c))  # fmt: skip
    assert again == []  # every chunk was done: nothing runs
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    # without a chunk size, a resume takes the store's; another one is named, not "a
    # different study"
    c = mc.run(wr, SAMPLES, T, n=40, store=path, progress=False,
               on_chunk=lambda c, lo, hi: again.append(c))  # fmt: skip
    assert again == [] and c.settings["chunk_size"] == 16
    with pytest.raises(ValueError, match=r"written in chunks of 16 runs, not 8: to resume it, "
                                         r"pass chunk_size=16"):  # fmt: skip
        mc.run(wr, SAMPLES, T, n=40, chunk_size=8, store=path, progress=False)
    c = mc.open_study(path)
    np.testing.assert_array_equal(c.samples["d0"], a.samples["d0"])
    # the units come back from the store (each variable's `units`), as the system gives them
    assert c.units == a.units == b.units
    assert (a.units["d0"], a.units["ise"], a.units["control_rate_rms"]) == ("1/s²", "rad² s",
                                                                            "rad/s")  # fmt: skip
    assert "gamma" not in a.units and "status" not in a.units  # none given: none invented
    ds = c.to_xarray()
    assert ds["d0"].attrs["units"] == "1/s²" and "units" not in ds["gamma"].attrs
    with pytest.raises(ValueError, match=r"holds a different study \(it differs in .*n"):
        mc.run(wr, SAMPLES, T, n=48, chunk_size=16, store=path, progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        mc.run(wr, SAMPLES, T, n=8, store=tmp_path / "file", progress=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="holds something else"):
        mc.run(wr, SAMPLES, T, n=8, store=tmp_path / "other", progress=False)
    # a damaged store is named as such (not a JSON or zarr traceback)
    (path / "jaxmrac_study.json").write_text("{not json")
    for f in (lambda: mc.open_study(path),
              lambda: mc.run(wr, SAMPLES, T, n=40, chunk_size=16, store=path, progress=False)):  # fmt: skip
        with pytest.raises(ValueError, match="is damaged"):
            f()


KILLED = textwrap.dedent(
    """
    import sys, time, jax
    jax.config.update("jax_enable_x64", True)
    import jaxmrac as jm
    from jaxmrac import montecarlo as mc
    wr = jm.scenarios.wing_rock(mu=85.0)
    slow = sys.argv[2] == "slow"
    mc.run(wr, {"d0": mc.uniform(0.7, 1.3), "gamma": mc.loguniform(200.0, 2000.0)}, 3.0,
           n=160, seed=2, chunk_size=16, store=sys.argv[1], progress=False,
           on_chunk=lambda c, lo, hi: (print("chunk", c, flush=True),
                                       time.sleep(0.4 if slow else 0)))
    """
)


def test_a_study_killed_mid_way_resumes_to_the_uninterrupted_result(wr, tmp_path):
    script = tmp_path / "study.py"
    script.write_text(KILLED)
    path = tmp_path / "killed"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    p = subprocess.Popen([sys.executable, str(script), str(path), "slow"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    t0 = time.time()
    while time.time() - t0 < 120:
        if len(mc._store.done_chunks(path)) >= 3:
            break
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    done = sorted(mc._store.done_chunks(path))
    assert 3 <= len(done) < 10, done  # killed mid-way
    part = mc.open_study(path)
    written = np.zeros(160, bool)
    for c in done:
        written[16 * c : 16 * (c + 1)] = True
    assert np.all(part.metrics["status"][written] >= 0)  # recorded chunks are complete
    out = subprocess.run([sys.executable, str(script), str(path), "fast"], env=env,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    resumed_chunks = [int(line.split()[1]) for line in out.stdout.split("\n") if line]
    assert set(resumed_chunks) == set(range(10)) - set(done)  # only the missing ones ran
    resumed = mc.open_study(path)
    whole = mc.run(wr, {"d0": mc.uniform(0.7, 1.3), "gamma": mc.loguniform(200.0, 2000.0)},
                   3.0, n=160, seed=2, chunk_size=16, progress=False)  # fmt: skip
    for k in whole.metrics:
        np.testing.assert_array_equal(resumed.metrics[k], whole.metrics[k], err_msg=k)
    for k in whole.samples:
        np.testing.assert_array_equal(resumed.samples[k], whole.samples[k])


# ------------------------------------------------------------------------------ bad input


def test_bad_input_is_a_clear_error_before_anything_runs(wr):
    sc = jm.scenarios.spacecraft(4)
    with pytest.raises(ValueError, match=r"samples\['Lambda'\] must be a finite number > 0"):
        mc.run(sc, {"Lambda": mc.uniform(-0.5, 1.5)}, T, n=50, progress=False)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['lambda'\]; this system has"):
        mc.run(wr, {"lambda": mc.uniform(0.5, 1.5)}, T, n=4, progress=False)
    with pytest.raises(ValueError, match="has 3 runs, the study has n=4"):
        mc.run(wr, {"d0": mc.uniform(0.5, 1.5), "gamma": np.ones(3)}, T, n=4, progress=False)
    with pytest.raises(ValueError, match="chunk_size"):
        mc.run(wr, SAMPLES, T, n=4, chunk_size=0, progress=False)
    with pytest.raises(ValueError, match="samples must be a non-empty dict"):
        mc.run(wr, {}, T, n=4, progress=False)
    with pytest.raises(ValueError, match="n is needed"):
        mc.run(wr, SAMPLES, T, progress=False)
    with pytest.raises(ValueError, match="n must be"):
        mc.run(wr, SAMPLES, T, n=0, progress=False)
    with pytest.raises(ValueError, match=r"must have shape \(n, 3\)"):
        mc.run(sc, {"Lambda": np.ones(5)}, T, progress=False)
    with pytest.raises(ValueError, match="low must not exceed high"):
        mc.uniform(2.0, 1.0)
    with pytest.raises(ValueError, match="low"):
        mc.loguniform(0.0, 1.0)
    with pytest.raises(ValueError, match="full factorial of 3 runs"):
        mc.run(wr, {"mu": mc.grid([60.0, 70.0, 80.0])}, T, n=4, progress=False)
    # each argument named (numbers that are strings or bools are refused, as NumPy would
    # read them), before any store exists or anything runs
    with pytest.raises(ValueError, match="uniform low must be a number"):
        mc.uniform("0.5", 1.5)
    with pytest.raises(ValueError, match="must hold numbers, not booleans"):
        mc.grid([True, False])
    with pytest.raises(ValueError, match="a sampler class: call it"):
        mc.run(wr, {"gamma": mc.uniform}, T, n=2, progress=False)
    with pytest.raises(ValueError, match="below 2\\*\\*63"):
        mc.run(wr, SAMPLES, T, n=2, seed=2**64, progress=False)
    with pytest.raises(ValueError, match="executor must be a Dask distributed.Client"):
        mc.run(wr, SAMPLES, T, n=2, executor="local", store="unused", progress=False)
    with pytest.raises(ValueError, match="on_chunk must be a function"):
        mc.run(wr, SAMPLES, T, n=2, on_chunk=3, progress=False)
    with pytest.raises(ValueError, match="store must be a folder path"):
        mc.run(wr, SAMPLES, T, n=2, store=123, progress=False)
    with pytest.raises(ValueError, match="wilson needs 0 <= k <= n"):
        mc.wilson(5, 4)
    with pytest.raises(ValueError, match="k must be a non-negative int"):
        mc.wilson(1.5, 5)
    with pytest.raises(ValueError, match="compare needs a dict"):
        mc.compare([1, 2])


def test_run_under_jax_distributed_is_refused_with_the_way_out(wr, monkeypatch):
    # (no multi-host machine here: the process count is what run reads)
    monkeypatch.setattr(jax, "process_count", lambda: 2)
    with pytest.raises(ValueError, match=r"not supported under jax.distributed \(2 processes\)"):
        mc.run(wr, SAMPLES, T, n=4, progress=False)
    # this process' own devices: a study of its own, as in one process
    study = mc.run(wr, SAMPLES, T, n=4, devices=jax.local_devices(), progress=False)
    assert study.complete


# ------------------------------------------------------------------------------ plots, CLI


def test_plots_mark_the_stopped_runs_and_save_every_format(wr, tmp_path):
    from jaxmrac import plotting

    study = mc.run(wr, {"d0": mc.grid([0.5, 0.8, 1.0, 1.2]), "gamma": mc.grid([300.0, 1000.0])},
                   8.0, progress=False)  # fmt: skip
    k = int(np.sum(~study.bounded))
    assert 0 < k < study.n
    ax = plotting.study_map(study, "d0", "gamma", "ise")
    crosses = sum(len(c.get_offsets()) for c in ax.collections[1:])
    assert crosses == k  # every stopped run drawn as a cross, none by its truncated ISE
    mesh = np.ma.masked_invalid(ax.collections[0].get_array())
    assert int(np.sum(~np.ma.getmaskarray(mesh))) == study.n - k
    ax = plotting.cdf({"a": study}, "ise")
    y = ax.lines[0].get_ydata()
    assert y[-1] == pytest.approx((study.n - k) / study.n)  # ends at the bounded fraction
    ax = plotting.histogram(study, "ise")
    assert f"{k} stopped, not shown" in ax.get_legend().get_texts()[0].get_text()
    assert ax.get_xlabel() == "ISE ∫|y_r − y_m|² dt (rad² s)"  # the wing rock's units
    ax = plotting.scatter(study, "d0", "ise", xlabel="d0 (-)", ylabel="ISE (rad² s)")
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("d0 (-)", "ISE (rad² s)")  # as given
    ax = plotting.study_map(study, "d0", "gamma", "max_abs_error")
    # (γ's unit depends on the basis: the thesis gives none, so the name alone)
    assert ax.get_xlabel() == "d0 (1/s²)" and ax.get_ylabel() == "gamma"
    assert ax.figure.axes[1].get_ylabel() == "max |y_r − y_m| (rad)"  # the colour bar's
    plotting.study_map(study, "d0", "gamma")  # by status
    for suffix in ("png", "pdf", "svg"):
        p = plotting.save(ax, tmp_path / f"h.{suffix}")
        assert p.stat().st_size > 1000
    with pytest.raises(ValueError, match="must end in .png, .pdf or .svg"):
        plotting.save(ax, tmp_path / "h.jpg")
    with pytest.raises(ValueError, match="not a sampled name"):
        plotting.study_map(study, "mu", "gamma")
    with pytest.raises(ValueError, match=r"'bogus' is not a metric of arms\['a'\]"):
        plotting.cdf({"a": study}, "bogus")
    with pytest.raises(ValueError, match="must be a jaxmrac.montecarlo.Study"):
        plotting.histogram([study])
    with pytest.raises(ValueError, match="must be a matplotlib Axes or Figure"):
        plotting.save(None, tmp_path / "h.png")
    with pytest.raises(ValueError, match="is a scalar per run"):
        plotting.scatter(study, "d0", "ise", x_index=5)
    with pytest.raises(
        ValueError, match=r"path must be a file path \(str or os.PathLike\), got None"
    ):
        plotting.save(ax, None)
    with pytest.raises(
        ValueError, match=r"vmin must be below vmax \(the colour scale\), got 2 >= 1"
    ):
        plotting.study_map(study, "d0", "gamma", "ise", vmin=2, vmax=1)


def test_infinite_metric_values_are_quantiles_and_left_out_of_histograms(tmp_path):
    # a settling time that never came is +inf: NumPy's linear quantile gives NaN between two
    # infinities and at an exact rank next to one; by hand, over the sorted values
    v = np.array([3.0, 1.0, np.inf, 2.0, np.inf, np.inf, 4.0, 5.0])  # sorted: 1..5, inf x 3
    s = np.sort(v)
    for q in (0.0, 0.25, 0.5, 4 / 7, 0.6, 0.95, 1.0):
        h = 7 * q  # the rank; between two values, the line from one to the next (inf: inf)
        lo, hi = int(np.floor(h)), int(np.ceil(h))
        if lo == hi or s[lo] == np.inf:
            want = s[lo]
        else:
            want = np.inf if s[hi] == np.inf else s[lo] + (s[hi] - s[lo]) * (h - lo)
        assert mc.quantile(v, q) == pytest.approx(want, rel=1e-15), q
    assert (mc.quantile(v, 0.5), mc.quantile(v, 4 / 7), mc.quantile(v, 0.95)) == (4.5, 5.0,
                                                                                np.inf)  # fmt: skip
    np.testing.assert_equal(mc.quantile(v[v < 9], 0.3), np.quantile(v[v < 9], 0.3))
    from jaxmrac import plotting

    study = mc.Study({"x": np.arange(8.0)}, {"settle": v, "status": np.zeros(8, np.int32)}, {})
    ax = plotting.histogram(study, "settle")
    assert "0 stopped, 3 not finite, not shown" in ax.get_legend().get_texts()[0].get_text()
    assert "inf" in str(study.summary(by="settle"))  # (not nan)
    # stopped runs of a study without t_diverged (made by hand): listed, in run order
    st = np.array([0, 2, 0, 1, 0, 0, 0, 0], np.int32)
    hand = mc.Study({"x": np.arange(8.0)}, {"settle": v, "status": st}, {})
    assert [i for i, *_ in hand.summary(by="settle").earliest_stopped] == [1, 3]


def test_a_gridded_map_keeps_a_positive_axis_positive_and_its_cells_on_their_values():
    from jaxmrac import plotting

    # gamma on [100, 1000] (linear): the cells' edges are halfway between the values, and the
    # outer one stays above 0 (a linear extension put it at -350); unsorted grids are drawn
    # sorted, each value in its own cell
    v = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])  # (x, y)
    ax = plotting.robustness_map([0.8, 0.4, 1.2], [1000.0, 100.0], v)
    mesh = ax.collections[0]
    assert ax.get_ylim()[0] > 0
    xs, ys = mesh.get_coordinates()[0, :, 0], mesh.get_coordinates()[:, 0, 1]
    np.testing.assert_allclose(xs, [0.2, 0.6, 1.0, 1.4])
    np.testing.assert_allclose(ys, [100.0**2 / 550.0, 550.0, 1450.0])
    # row j of the image is y's j-th sorted value, column i x's: x = 0.4 (row 1 of v), y = 100
    # (column 1 of v) is cell (0, 0)
    img = np.asarray(mesh.get_array()).reshape(2, 3)
    np.testing.assert_array_equal(img, [[4.0, 2.0, 6.0], [3.0, 1.0, 5.0]])
    with pytest.raises(ValueError, match="x of a gridded map .* must hold distinct values"):
        plotting.robustness_map([0.8, 0.8, 1.2], [1000.0, 100.0], v)
    ax = plotting.robustness_map([1.0, 10.0], [100.0, 1000.0], v[:2], log_y=True)
    np.testing.assert_allclose(ax.collections[0].get_coordinates()[:, 0, 1],
                               [10**1.5, 10**2.5, 10**3.5])  # fmt: skip


def test_robustness_map_leaves_runs_not_run_out_and_checks_its_shapes():
    from jaxmrac import plotting

    x, y = np.arange(4.0), np.arange(4.0)
    ax = plotting.robustness_map(x, y, None, status=[0, -1, 1, 0])  # -1: not run yet
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["ok", "error_bound"]
    ax = plotting.robustness_map(x, y, np.ones(4), status=[0, -1, 1, 0])
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["stopped: error_bound"]
    with pytest.raises(ValueError, match=r"status must have shape \(4,\)"):
        plotting.robustness_map(x, y, np.ones(4), status=[0, 1])
    with pytest.raises(ValueError, match="give value="):
        plotting.robustness_map(x, y, None)
    with pytest.raises(ValueError, match=r"y must be finite to be drawn.*mu = inf"):
        plotting.robustness_map(x, [1.0, 2.0, np.inf, 3.0], np.ones(4))
    with pytest.raises(ValueError, match=r"value must have shape \(4, 3\)"):
        plotting.robustness_map(x, np.arange(3.0), np.ones((3, 4)))
    with pytest.raises(ValueError, match=r"log_x=True needs x > 0 .*got min 0: give log_x=False"):
        plotting.robustness_map(x, y, np.ones(4), log_x=True)  # (x starts at 0)
    with pytest.raises(ValueError, match="vmax must be a real number"):
        plotting.robustness_map(x, y, np.ones(4), vmax="1")


def test_paired_comparison_counts_the_runs_only_one_arm_stopped(wr):
    # two arms on the same 40 samples where each arm stops some runs (d0 far below 1): the
    # counts and the statistics from the statuses and values by hand
    samples = {"d0": mc.uniform(0.5, 1.5)}
    a = mc.run(wr, samples, 8.0, n=40, seed=1, progress=False)
    b = mc.run(wr.replace(mu=60.0), samples, 8.0, n=40, seed=1, progress=False)
    oka, okb = a.metrics["status"] == 0, b.metrics["status"] == 0
    assert 0 < np.sum(~oka) < 40 and np.sum(oka != okb) > 0  # (not a vacuous comparison)
    c = mc.compare({"mu 85": a, "mu 60": b})
    p = c.paired["mu 60"]
    assert p["only_this_stopped"] == int(np.sum(~okb & oka))
    assert p["only_reference_stopped"] == int(np.sum(okb & ~oka))
    assert p["both_bounded"] == int(np.sum(oka & okb))
    d = b.metrics["ise"][oka & okb] - a.metrics["ise"][oka & okb]
    assert p["median_difference"] == pytest.approx(np.median(d))
    for name, arm, ok in (("mu 85", a, oka), ("mu 60", b, okb)):
        k = int(np.sum(~ok))
        assert c.arms[name]["stopped"] == k / 40
        assert c.arms[name]["stopped_ci"] == pytest.approx(mc.wilson(k, 40))
        assert c.arms[name]["median"] == pytest.approx(np.median(arm.metrics["ise"][ok]))
        assert c.arms[name]["q95"] == pytest.approx(np.quantile(arm.metrics["ise"][ok], 0.95))


def test_paired_comparison_needs_the_same_samples(wr):
    a = mc.run(wr, SAMPLES, T, n=16, seed=1, progress=False)
    b = mc.run(wr.replace(mu=60.0), SAMPLES, T, n=16, seed=1, progress=False)
    c = mc.compare({"mu 85": a, "mu 60": b})
    both = a.bounded & b.bounded
    d = b.metrics["ise"][both] - a.metrics["ise"][both]
    assert c.paired["mu 60"]["median_difference"] == pytest.approx(np.median(d))
    assert c.paired["mu 60"]["both_bounded"] == int(both.sum())
    other = mc.run(wr, SAMPLES, T, n=16, seed=2, progress=False)
    with pytest.raises(
        ValueError, match=r"not run on the same samples, seed.*\(it differs in its seed\)"
    ):
        mc.compare({"a": a, "b": other})
    with pytest.raises(ValueError, match="metric='status' is a cause code, not a quantity"):
        mc.compare({"mu 85": a, "mu 60": b}, metric="status")


def test_cli_runs_a_study_and_prints_its_summary(tmp_path, capsys):
    from jaxmrac import cli

    store = tmp_path / "cli_study"
    rc = cli.main(["montecarlo", "wing_rock", "--set", "mu=85.0", "--n", "24", "--sample",
                   "d0=uniform(0.7, 1.3)", "--t-final", "2", "--store", str(store),
                   "--no-progress", "--no-cache", "--chunk-size", "8"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0 and "24 runs" in out and "stopped (any)" in out
    assert mc.open_study(store).n == 24
    assert cli.main(["montecarlo", "wing_rock", "--n", "4", "--sample", "d0=exp(1)"]) == 2
    assert "unknown sampler 'exp'" in capsys.readouterr().err
    assert cli.main(["montecarlo", "wing_rock", "--n", "4", "--sample", "lam=uniform(1, 2)",
                     "--no-progress", "--no-cache"]) == 2  # fmt: skip
    assert "unknown parameter(s) ['lam']" in capsys.readouterr().err
    base = ["montecarlo", "wing_rock", "--t-final", "0.1", "--no-progress", "--no-cache"]
    for extra, message in (  # errors in the command line's words, one line each
        (["--n", "3", "--sample", "d0=grid([1.0, 1.1])"],
         "--n 3 but the grid names ['d0'] make a full factorial of 2 runs: give --n 2"),
        (["--set", "mu=85", "--set", "mu=80", "--sample", "d0=uniform(1, 2)"],
         "--set mu is given twice"),
        (["--n", "2", "--sample", "d0=uniform(1, high=2, low=0)"], "uniform takes (low, high)"),
        (["--n", "2", "--sample", "d0=uniform(*x)"], "'*x' is not a list of Python literals"),
        (["--n", "0", "--sample", "d0=uniform(1, 2)"], "--n must be a positive int, got 0"),
        (["--n", "2", "--chunk-size", "0", "--sample", "d0=uniform(1, 2)"],
         "--chunk-size must be a positive int"),
        (["--n", "2", "--sample", "d0=uniform(1.5, 0.5)"], "--sample d0: low must not exceed high"),
    ):  # fmt: skip
        assert cli.main(base + extra) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    # samplers take keywords as in Python
    assert cli.samples_of(["d0=uniform(low=0.5, high=1.5)"])["d0"] == mc.uniform(0.5, 1.5)


@pytest.mark.slow
def test_example_maps(tmp_path):
    from helpers import assert_every_format

    from jaxmrac import figures
    from jaxmrac.figures import montecarlo_maps

    with figures.save_options(figures.FORMATS):
        r = montecarlo_maps.reproduce_maps(tmp_path)
    assert len(r.paths) == 4
    assert_every_format(r.paths)
    frac = {c.name: c.value for c in r.claims}
    assert 0.2 < frac["wing rock, mu x b-scale: fraction of the grid stopped"] < 0.9


def test_quasi_random_designs_are_joint_over_names(wr):
    """Two Sobol names fill their square evenly (drawn one name at a time, each name's
    sequence would start alike and the pairs would be correlated)."""
    vals, _ = mc._study.draw(wr, {"d0": mc.sobol(0.0, 1.0), "gamma": mc.sobol(0.0, 1.0)}, 256, 0)
    cells = np.floor(vals["d0"] * 4).astype(int) * 4 + np.floor(vals["gamma"] * 4).astype(int)
    assert np.all(np.bincount(cells, minlength=16) == 16)
    assert abs(np.corrcoef(vals["d0"], vals["gamma"])[0, 1]) < 0.05
    lh, _ = mc._study.draw(wr, {"d0": mc.latin_hypercube(0, 1), "mu": mc.latin_hypercube(0, 1)},
                           40, 0)  # fmt: skip
    for k in ("d0", "mu"):
        assert sorted(np.floor(lh[k] * 40).astype(int).tolist()) == list(range(40))


def test_a_partial_store_counts_the_runs_not_yet_run_apart(wr, tmp_path):
    path = tmp_path / "partial"

    class Stop(Exception):
        pass

    def stop_after_first(c, lo, hi):
        raise Stop

    with pytest.raises(Stop):
        mc.run(wr, SAMPLES, T, n=32, chunk_size=16, store=path, progress=False,
               on_chunk=stop_after_first)  # fmt: skip
    part = mc.open_study(path)
    assert not part.complete and int(part.ran.sum()) == 16
    s = part.summary()
    assert s.n == 16 and s.not_run == 16 and "not run yet" in str(s)
    assert (part.to_pandas()["status"] == "not_run").sum() == 16
    from jaxmrac import plotting

    ax = plotting.cdf(part, "ise")
    k = int(np.sum(part.ran & ~part.bounded))
    assert ax.lines[0].get_ydata()[-1] == pytest.approx((16 - k) / 16)


def test_a_chunk_cut_off_mid_write_reads_as_not_run_and_is_rewritten(wr, tmp_path):
    # a kill between a chunk's arrays and its marker: the arrays hold part of the chunk, the
    # marker is missing; the store reads the chunk as not run, and a resume writes it again
    import zarr

    path = tmp_path / "cut"
    whole = mc.run(wr, SAMPLES, T, n=32, chunk_size=16, store=path, progress=False)
    os.remove(path / "done" / "1")
    group = zarr.open_group(str(path / "results.zarr"), mode="r+")
    group["ise"][16:32] = 123.0  # (part of the chunk written, the rest as before)
    part = mc.open_study(path)
    assert not part.complete and int(part.ran.sum()) == 16
    assert np.all(part.metrics["status"][16:] == -1) and np.all(np.isnan(part.metrics["ise"][16:]))
    assert part.summary().not_run == 16
    seen = []
    again = mc.run(wr, SAMPLES, T, n=32, chunk_size=16, store=path, progress=False,
                   on_chunk=lambda c, lo, hi: seen.append(c))  # fmt: skip
    assert seen == [1]
    for k in whole.metrics:
        np.testing.assert_array_equal(again.metrics[k], whole.metrics[k], err_msg=k)


def test_what_a_make_function_builds_is_checked_before_any_chunk_runs(wr, tmp_path):
    d0 = np.ones(32)
    d0[20] = -1.0  # (in the second chunk: the first must not run either)
    seen = []
    with pytest.raises(ValueError, match=r"run 20 of the batch: d0"):
        mc.run(_Scale(wr, 1.0), {"d0": d0}, T, chunk_size=16, store=tmp_path / "s",
               study_id="neg", progress=False, on_chunk=lambda c, lo, hi: seen.append(c))  # fmt: skip
    assert seen == [] and not (tmp_path / "s").exists()


class _Scale:
    def __init__(self, base, s):
        self.base, self.s = base, s

    def __call__(self, v):
        return self.base.replace(d0=v["d0"] * self.s)


def test_the_specification_tells_make_functions_apart(wr, tmp_path):
    vals = {"d0": np.linspace(0.8, 1.2, 8)}
    mc.run(_Scale(wr, 1.0), vals, T, store=tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match=r"holds a different study \(it differs in \['system'\]"):
        mc.run(_Scale(wr, 1.1), vals, T, store=tmp_path / "a", progress=False)
    lam = lambda v: wr.replace(d0=v["d0"])  # noqa: E731
    with pytest.raises(ValueError, match="cannot be pickled"):
        mc.run(lam, vals, T, store=tmp_path / "b", progress=False)
    s = mc.run(lam, vals, T, store=tmp_path / "b", study_id="d0 line", progress=False)
    assert s.settings["study_id"] == "d0 line"
    # a make function's names are its own (no unit); the metrics' units are its system's
    assert "d0" not in s.units and s.units["max_abs_error"] == "rad"


def test_a_module_level_make_is_told_apart_by_what_it_builds(wr, tmp_path, monkeypatch):
    # pickle names a module-level function only: its global base system changed between two
    # runs of a script must make a different study, not resume the old one's results
    (tmp_path / "mc_make_mod.py").write_text(textwrap.dedent(
        """
        import jaxmrac as jm
        BASE = jm.scenarios.wing_rock(mu=85.0)
        def make(v):
            if "d0" in {"d0", "gamma", "mu"}:  # a frozenset constant: its order is seeded
                return BASE.replace(d0=v["d0"])
        """
    ))  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    import mc_make_mod

    vals = {"d0": np.linspace(0.8, 1.2, 4)}
    a = mc.run(mc_make_mod.make, vals, T, store=tmp_path / "s", progress=False)
    assert a.complete
    ran = []  # unchanged, it resumes: nothing runs
    mc.run(mc_make_mod.make, vals, T, store=tmp_path / "s", progress=False,
           on_chunk=lambda *c: ran.append(c))  # fmt: skip
    assert ran == []
    # and its hash is the same in another process, whatever the string hash's seed
    code = ("import sys, jax; jax.config.update('jax_enable_x64', True); import jax.numpy as jnp; "
            "sys.path.insert(0, sys.argv[1]); import mc_make_mod as m; "
            "from jaxmrac.montecarlo._study import make_hash; "
            "print(make_hash(m.make, m.make({'d0': jnp.asarray(0.8)})))")  # fmt: skip
    hashes = {subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                             text=True, env=dict(os.environ, PYTHONHASHSEED=seed),
                             check=True).stdout.strip() for seed in ("1", "2", "3")}  # fmt: skip
    assert (
        len(hashes) == 1
        and json.loads((tmp_path / "s" / "jaxmrac_study.json").read_text())["system"] in hashes
    )
    monkeypatch.setattr(mc_make_mod, "BASE", wr.replace(mu=30.0))
    with pytest.raises(ValueError, match=r"holds a different study \(it differs in \['system'\]"):
        mc.run(mc_make_mod.make, vals, T, store=tmp_path / "s", progress=False)


def test_stores_written_before_the_hash_version(wr, tmp_path):
    # a ClosedLoop study's hash did not change: its store resumes; a make function's did, and
    # its store says why it is refused
    vals = {"d0": np.linspace(0.8, 1.2, 4)}
    for system, path in ((wr, tmp_path / "loop"), (_Scale(wr, 1.0), tmp_path / "make")):
        mc.run(system, vals, T, store=path, progress=False)
        spec_file = path / "jaxmrac_study.json"
        spec = json.loads(spec_file.read_text())
        del spec["system_hash_version"]
        if path.name == "make":
            spec["system"] = "0123456789abcdef"  # the pickle-only hash of an earlier version
        spec_file.write_text(json.dumps(spec))
    import zarr  # (and before units were kept: no `units` attributes)

    group = zarr.open_group(str(tmp_path / "loop" / "results.zarr"), mode="r+")
    for name in ("d0", "ise", "max_abs_error"):
        del group[name].attrs["units"]
    assert mc.open_study(tmp_path / "loop").units.get("ise") is None  # none in the store
    ran = []
    old = mc.run(wr, vals, T, store=tmp_path / "loop", progress=False,
                 on_chunk=lambda *c: ran.append(c))  # fmt: skip
    assert ran == []
    assert old.units["d0"] == "1/s²" and old.units["ise"] == "rad² s"  # the system's, on resume
    assert mc.open_study(tmp_path / "loop").units == old.units  # (and written back)
    with pytest.raises(ValueError, match="written by an earlier jaxmrac"):
        mc.run(_Scale(wr, 1.0), vals, T, store=tmp_path / "make", progress=False)


def test_a_wrong_argument_leaves_no_store_and_partial_arms_are_not_compared(
    wr, tmp_path, monkeypatch
):
    for bad, match in (({"t_final": 1.0013}, "t_final"), ({"layout": "bogus"}, "layout"),
                       ({"metrics": {"x": 3}}, r"metrics\['x'\]")):  # fmt: skip
        path = tmp_path / f"s_{len(match)}"
        kw = dict(t_final=T) | bad
        t_final = kw.pop("t_final")
        with pytest.raises(ValueError, match=match):
            mc.run(wr, SAMPLES, t_final, n=8, store=path, progress=False, **kw)
        assert not path.exists()  # nothing left behind that would refuse the corrected rerun
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ValueError, match=r"store='.*a_file/s' cannot be created"):
        mc.run(wr, SAMPLES, T, n=8, store=tmp_path / "a_file" / "s", progress=False)

    # a new store's arrays are written on a thread while the first chunk compiles: what that
    # thread raises reaches the caller (a full disk: as a folder that cannot be written)
    def full_disk(*args):
        raise OSError(28, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(_store, "_create", full_disk)
        with pytest.raises(ValueError, match=r"store='.*s_bg' cannot be created \(No space left"):
            mc.run(wr, SAMPLES, T, n=8, store=tmp_path / "s_bg", progress=False)

    # a study stopped after its store's creation began (here by its first chunk) leaves no
    # thread still writing the store: a rerun on the same folder finds it complete
    def boom(*args, **kw):
        raise RuntimeError("boom")

    with monkeypatch.context() as m:
        m.setattr(BatchRunner, "_call", boom)
        with pytest.raises(RuntimeError, match="boom"):
            mc.run(wr, SAMPLES, T, n=8, store=tmp_path / "s_retry", progress=False)
    assert not [t for t in threading.enumerate() if t.name == "jaxmrac-store" and t.is_alive()]
    assert (tmp_path / "s_retry" / _store.SPEC).exists()
    assert mc.run(wr, SAMPLES, T, n=8, store=tmp_path / "s_retry", progress=False).complete
    # a sample of a make function named like a metric would collide with its column
    with pytest.raises(ValueError, match=r"sample name\(s\) \['ise'\] are also the name"):
        mc.run(lambda v: wr.replace(d0=v["ise"]), {"ise": np.ones(2)}, T, progress=False)
    # a metric named like a sampled parameter would overwrite its column
    with pytest.raises(ValueError, match=r"metric name\(s\) \['gamma'\] are also the name"):
        mc.run(wr, SAMPLES, T, n=4, metrics={"gamma": jm.sim.metrics.MaxAbs("u_ad")},
               progress=False)  # fmt: skip

    class Stop(Exception):
        pass

    def stop(c, lo, hi):
        raise Stop

    with pytest.raises(Stop):
        mc.run(wr, SAMPLES, T, n=32, chunk_size=16, store=tmp_path / "p", progress=False,
               on_chunk=stop)  # fmt: skip
    full = mc.run(wr, SAMPLES, T, n=32, chunk_size=16, progress=False)
    with pytest.raises(ValueError, match=r"arm 'part' is a partial store \(16 of 32 runs"):
        mc.compare({"full": full, "part": mc.open_study(tmp_path / "p")})


def test_a_range_error_over_many_samples_names_the_first_runs_only(wr):
    d0 = np.ones(100000)
    d0[[7, 99]] = -1.0
    with pytest.raises(ValueError) as err:
        mc.run(wr, {"d0": d0}, T, progress=False)
    msg = str(err.value)
    assert "2 of 100000 entries that are not" in msg and "[7] = -1.0, [99] = -1.0" in msg
    assert len(msg) < 400


def test_the_progress_bar_shows_runs_per_second_and_the_fraction_stopped(wr, capsys):
    mc.run(wr, SAMPLES, T, n=32, chunk_size=16, progress=True)
    err = capsys.readouterr().err.replace("\r", "\n").splitlines()
    last = [line for line in err if line.strip()][-1]
    assert "32/32" in last and "run/s" in last and "stopped=" in last
    mc.run(wr, SAMPLES, T, n=32, chunk_size=16, progress=False)
    assert capsys.readouterr().err == ""


def test_more_bad_input(wr):
    with pytest.raises(ValueError, match="seed must be a nonnegative integer"):
        mc.run(wr, SAMPLES, T, n=4, seed=-1, progress=False)
    with pytest.raises(ValueError, match="low must be below high"):
        mc.truncnormal(1.0, 0.1, 1.0, 1.0)
    sc = jm.scenarios.spacecraft(4)
    with pytest.raises(ValueError, match=r"do not fit the parameter's shape \(3,\)"):
        mc.run(sc, {"Lambda": mc.grid(np.ones((2, 2)))}, T, progress=False)
    with pytest.raises(ValueError, match="keys must hold one key per run"):
        mc.run(wr, SAMPLES, T, n=4, keys=mc.run_keys(0, 3), progress=False)
    with pytest.raises(ValueError, match="progress must be True or False"):
        mc.run(wr, SAMPLES, T, n=4, progress="no")  # (a non-empty string is truthy)
    # a column of the store is a zarr array: '/' would make a group, a '.' name a hidden file
    # (these were written, and only reading the store back failed, after the whole study)
    for col in ("a/b", "a\\b", ".", "..", ".x", "zarr.json"):
        with pytest.raises(ValueError, match=rf"sample name {re.escape(repr(col))} cannot name"):
            mc.run(lambda v, c=col: wr.replace(d0=v[c]), {col: np.ones(2)}, T, progress=False)
    with pytest.raises(ValueError, match="metric name 'u/2' cannot name a column"):
        mc.run(wr, SAMPLES, T, n=4, metrics={"u/2": jm.sim.metrics.ISE()}, progress=False)
    # more runs than this machine's memory holds: said before anything is drawn
    with pytest.raises(ValueError, match=r"n=1000000000000000 runs need .* GiB of host memory"):
        mc.run(wr, SAMPLES, T, n=10**15, progress=False)
    big = {"d0": mc.grid(np.linspace(0.5, 1.5, 10**6)), "gamma": mc.grid(np.ones(10**6))}
    with pytest.raises(ValueError, match=r"n=1000000000000 runs need"):
        mc.run(wr, big, T, progress=False)


def test_a_log_cdf_of_a_study_whose_runs_all_stopped_saves(wr, tmp_path):
    # no positive value to put on a log axis: the CDF stays linear instead of failing in
    # matplotlib when saved; a string is no flag
    from jaxmrac import plotting

    st = mc.run(wr, {"delta_gain": [50.0, 80.0]}, 0.5, progress=False)
    assert not st.bounded.any()
    ax = plotting.cdf(st, log_x=True)
    assert ax.get_xscale() == "linear"
    plotting.save(ax, tmp_path / "cdf.png")
    with pytest.raises(ValueError, match="log_x must be True or False"):
        plotting.cdf(st, log_x="no")
