"""Streaming metrics (`jaxmrac.sim.metrics`): each equals the same quantity computed from the
saved histories (a plain NumPy reference), a user-written metric plugs in, the high-pass RMS
agrees with SciPy, and batches give the same metrics in both layouts."""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal
from helpers import spacecraft

import jaxmrac as jm
from jaxmrac.ops import sum0
from jaxmrac.sim import metrics as M

DT = 0.005


class AbsIntegral(M.AbstractMetric):
    """A user's metric: ∫ |u_ad| dt (the effort of the adaptive element)."""

    batch_trailing: ClassVar[bool] = True  # (it reduces the leading axis only: sum0)

    def init(self, signals, dt):
        return jnp.zeros((), signals.u_ad.dtype)

    def update(self, state, signals, k, dt):
        return state + dt * sum0(jnp.abs(signals.u_ad))


USER = {
    "ise_2": M.ISE(t0=2.0),
    "max_err_2": M.MaxAbsError(t0=2.0),
    "max_uad_1": M.MaxAbs("u_ad", t0=1.0),
    "rate": M.ControlRateRMS(),
    "overshoot": M.Overshoot(),
    "settle": M.SettlingTime(band=0.05),
    "effort": AbsIntegral(),
}


def _run(system, T):
    res = jm.simulate(system, T, metrics=USER)
    h = {k: np.asarray(getattr(res, k)) for k in ("t", "y_r", "y_m", "u", "u_ad", "r")}
    return res, h


def test_user_metrics_equal_the_histories():
    res, h = _run(jm.scenarios.wing_rock(mu=85.0), 6.0)
    m = res.metrics
    t, err = h["t"], (h["y_r"] - h["y_m"])[:, 0]
    w2 = t >= 2.0 - 1e-12
    np.testing.assert_allclose(m["ise_2"], DT * np.sum(err[w2] ** 2), rtol=1e-12)
    np.testing.assert_allclose(m["max_err_2"], np.max(np.abs(err[w2])), rtol=1e-15)
    np.testing.assert_allclose(m["max_uad_1"], np.max(np.abs(h["u_ad"][t >= 1.0 - 1e-12])), rtol=0)
    du = np.diff(h["u"][:, 0]) / DT
    np.testing.assert_allclose(m["rate"], np.sqrt(np.mean(du**2)), rtol=1e-12)
    np.testing.assert_allclose(m["rate"], m.control_rate_rms, rtol=1e-15)
    np.testing.assert_allclose(m["effort"], DT * np.sum(np.abs(h["u_ad"])), rtol=1e-12)
    assert float(m["effort"]) > 0.1  # the adaptive element acts: the check is not vacuous
    # the defaults are unchanged by extra metrics
    np.testing.assert_allclose(m.ise, DT * np.sum(err**2), rtol=1e-12)
    assert m["ise"] is m.ise


def test_overshoot_and_settling_time_equal_the_histories():
    # the nominal loop on the linear model overshoots its 60° step by ~3 % and settles
    res, h = _run(jm.scenarios.wing_rock(uncertainty=False, unmodeled=False, adaptive=False), 10.0)
    over = np.max((h["y_r"] - h["r"])[:, 0] / h["r"][0, 0])
    assert over > 0.01
    np.testing.assert_allclose(res.metrics["overshoot"], over, rtol=1e-12)
    outside = np.abs(h["y_r"] - h["r"])[:, 0] > 0.05 * np.abs(h["r"][:, 0])
    last = np.nonzero(outside)[0][-1]
    assert 0 < last < len(h["t"]) - 1  # settled within the run
    np.testing.assert_allclose(res.metrics["settle"], h["t"][last] + DT, rtol=1e-12)


def test_settling_time_is_inf_for_a_run_that_never_settles():
    res = jm.simulate(
        jm.scenarios.wing_rock(adaptive=False), 10.0, save=False, metrics={"s": M.SettlingTime()}
    )
    assert bool(res.diverged) and np.isinf(float(res.metrics["s"]))


def test_highpass_rms_streams_the_causal_cascade_and_agrees_with_filtfilt():
    """Streamed: exactly scipy's `sosfilt` of the history through the filter twice. Against the
    zero-phase `filtfilt` value of the figures (Ch. 3 noise, unfiltered law, seed 0, 20 s):
    the same |H|² magnitude, different edges and phase. Stated tolerance 2 % (measured here
    0.2-0.6 %; on the 100 s runs of Figs. 17-18 and 24-25, two seeds each, within 0.25 % for
    u_ad and Ŵ and within 1.7 % for u)."""
    sys = spacecraft(3, filtered=False)
    hp = {
        "uad": M.HighPassRMS("u_ad", 1.0),
        "W": M.HighPassRMS("W", 1.0),
        "u": M.HighPassRMS("u", 1.0),
        "uad_late": M.HighPassRMS("u_ad", 1.0, t0=5.0),
    }
    res = jm.simulate(sys, 20.0, jax.random.key(0), metrics=hp)
    uad = np.asarray(res.u_ad)
    W = np.concatenate([np.asarray(w).reshape(len(uad), -1) for w in res.W], axis=1)
    sos = hp["uad"].sections(DT)
    for name, x in (("uad", uad), ("W", W), ("u", np.asarray(res.u))):
        causal = float(np.sqrt(np.mean(scipy.signal.sosfilt(sos, x, axis=0) ** 2)))
        np.testing.assert_allclose(res.metrics[name], causal, rtol=1e-9)
        b, a = scipy.signal.butter(4, 1.0, "high", fs=1.0 / DT)
        zero_phase = float(np.sqrt(np.mean(scipy.signal.filtfilt(b, a, x, axis=0) ** 2)))
        rel = abs(float(res.metrics[name]) / zero_phase - 1.0)
        assert rel < 0.02, (name, rel)
    late = scipy.signal.sosfilt(sos, uad, axis=0)[np.asarray(res.t) >= 5.0 - 1e-12]
    np.testing.assert_allclose(res.metrics["uad_late"], np.sqrt(np.mean(late**2)), rtol=1e-9)


def test_metrics_in_batches_equal_vmap_in_both_layouts():
    base = jm.scenarios.wing_rock(mu=85.0)
    make = lambda s: eqx.tree_at(lambda m: m.plant.b, base, base.plant.b * s)
    scales = jnp.asarray(np.random.default_rng(0).uniform(0.8, 1.2, size=(5, 6)))
    mets = dict(USER, hp=M.HighPassRMS("u", 2.0), hpW=M.HighPassRMS("W", 2.0, order=2))
    # (3 s: the windows from t0 = 2 s hold samples; a window past the horizon is an error)
    want = jax.vmap(lambda s: jm.simulate(make(s), 3.0, save=False, metrics=mets).metrics)(scales)
    for layout in ("trailing", "vmap"):
        got = jm.simulate_batch(make, 3.0, params=scales, metrics=mets, layout=layout, chunk_size=2)
        for name in mets:
            np.testing.assert_allclose(got.metrics[name], want[name], rtol=1e-10, atol=1e-14)


def test_bad_metrics():
    s = jm.scenarios.wing_rock(mu=85.0)
    with pytest.raises(ValueError, match="metrics must be a dict"):
        jm.simulate(s, 1.0, metrics=[M.ISE()])
    with pytest.raises(ValueError, match="must be a jaxmrac.sim.metrics.AbstractMetric"):
        jm.simulate(s, 1.0, metrics={"x": lambda sig: sig.u})
    with pytest.raises(ValueError, match="is taken by a default metric"):
        jm.simulate(s, 1.0, metrics={"ise": M.ISE()})
    with pytest.raises(ValueError, match="signal must be one of"):
        M.MaxAbs("speed")
    with pytest.raises(ValueError, match="t0 must be a finite number >= 0"):
        M.ISE(t0=-1.0)
    with pytest.raises(ValueError, match="must be below the Nyquist frequency"):
        jm.simulate(s, 1.0, metrics={"hp": M.HighPassRMS("u", 150.0)})
    with pytest.raises(KeyError, match="no metric 'nope'"):
        jm.simulate(s, 1.0, save=False).metrics["nope"]
    # a window after the last sample (0.995 s of a 1 s run at dt = 0.005) read 0, a perfect run
    with pytest.raises(ValueError, match=r"after the last sample .* \(the last sample is at 0.995"):
        jm.simulate(s, 1.0, metrics={"late": M.ISE(t0=0.998)})
    assert M.ISE(t0=jnp.asarray(2.0)).t0 == 2.0  # (a static array broke the loop's trace)
    with pytest.raises(ValueError, match="t0 must be a real number"):
        M.ISE(t0="2")
    for name in ("", " "):
        with pytest.raises(ValueError, match="metric names must be non-empty str, got"):
            jm.simulate(s, 1.0, metrics={name: M.ISE()})


def test_piecewise_constant_switches_on_its_samples_in_float32_too():
    # k dt in float32 fell just below a grid-aligned switching time for some of them, and the
    # command switched one sample late
    times = [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.3]
    ref = jm.sim.PiecewiseConstant(times, np.arange(7.0)[:, None])
    s = eqx.tree_at(lambda s: s.reference, jm.scenarios.wing_rock(mu=85.0), ref)
    for dtype in (jnp.float64, jnp.float32):
        r = jm.simulate(jm.sim.astype(s, dtype), 0.5, save=jm.sim.SaveAt(signals=("t", "r")))
        t, cmd = np.asarray(r.t, float), np.asarray(r.r)[:, 0]
        assert r.r.dtype == dtype
        np.testing.assert_allclose(t[1:][np.diff(cmd) != 0], times[1:], atol=1e-6)
    for bad, message in (
        (([0.0, 0.6, 0.3], [[0.1], [0.2], [0.5]]), "strictly ascending"),
        (([0.0, 0.3, 0.3], [[0.1], [0.2], [0.5]]), "strictly ascending"),
        (([0.2, 0.5], [[0.1], [0.2]]), r"times\[0\] must be 0"),
        ((0.0, 0.1), "non-empty 1-D array"),
        ((["a"], [[1.0]]), "times must be numbers"),
    ):
        with pytest.raises(ValueError, match=message):
            jm.sim.PiecewiseConstant(*bad)


def test_metrics_run_in_float32():
    """The built-in metrics keep a float32 run in float32 (their constants take the signal's
    dtype) and agree with float64: 1e-3 relative on a 2 s wing-rock run."""
    s64 = jm.scenarios.wing_rock(mu=85.0)
    mets = {"hp": M.HighPassRMS("u", 2.0), "hpW": M.HighPassRMS("W", 2.0), "ise1": M.ISE(t0=1.0)}
    r64 = jm.simulate(s64, 2.0, save=False, metrics=mets).metrics
    r32 = jm.simulate(jm.sim.astype(s64, jnp.float32), 2.0, save=False, metrics=mets).metrics
    for name in mets:
        assert r32[name].dtype == jnp.float32, name
        np.testing.assert_allclose(float(r32[name]), float(r64[name]), rtol=1e-3)
    with pytest.raises(ValueError, match="has no adaptive element"):
        jm.simulate(
            jm.scenarios.wing_rock(adaptive=False), 1.0, metrics={"w": M.HighPassRMS("W", 1.0)}
        )


def test_rate_rms_on_the_host_equals_the_compiled_one_bitwise():
    """`rate_rms` with NumPy (what a Monte Carlo study records of runs on the CPU, compiling
    nothing) gives the values of `Metrics.control_rate_rms` on XLA:CPU, in the dtype of its
    sum, for float64 and float32, with the count as the loop keeps it (the sum's dtype) and as
    an integer; and those of a real run."""
    rng = np.random.default_rng(0)
    cpu = jax.devices("cpu")[0]
    for dtype in (np.float64, np.float32):
        s = (rng.lognormal(size=1000) * 1e3).astype(dtype)
        for n in (rng.integers(0, 7000, size=1000).astype(dtype), np.arange(1000, dtype=np.int32)):
            host = M.rate_rms(s, n, np)
            dev = np.asarray(M.rate_rms(jax.device_put(s, cpu), jax.device_put(n, cpu)))
            assert host.dtype == dev.dtype == dtype, dtype
            assert np.array_equal(host, dev), dtype
            ref = np.sqrt(s.astype(float) / np.maximum(n, 1))
            np.testing.assert_allclose(host, ref, rtol=1e-6)
    m = jm.simulate(jm.scenarios.wing_rock(mu=85.0), 1.0, save=False).metrics
    assert M.rate_rms(m.sum_du2, m.n_rate, np) == m.control_rate_rms


@pytest.mark.slow
def test_float32_sums_do_not_drift_over_a_million_samples():
    """1.2 M samples (6000 s of the wing rock at μ = 85) in float32: the streamed ISE and
    control-rate sums (compensated) equal a float64 sum of the run's own float32 histories to
    float32's accuracy (a naive float32 sum is 0.44 % low here), and the float64 run's to the
    difference of the trajectories; the time vector is k·dt, not quantised to float32."""
    T = 6000.0
    s64 = jm.scenarios.wing_rock(mu=85.0)
    s32 = jm.sim.astype(s64, jnp.float32)
    save = jm.sim.SaveAt(signals=("t", "y_r", "y_m", "u"))
    r32 = jm.simulate(s32, T, save=save)
    m32 = r32.metrics
    m64 = jm.simulate(s64, T, save=False).metrics
    n = round(T / s64.dt)
    assert m32.ise.dtype == jnp.float32 and int(m32.status) == jm.sim.Status.ok
    e = np.asarray(r32.y_r, np.float64) - np.asarray(r32.y_m, np.float64)
    ise_ref = s64.dt * np.sum(e * e)
    u = np.asarray(r32.u, np.float64)
    rate_ref = np.sqrt(np.mean(((u[1:] - u[:-1]) / s64.dt) ** 2))
    np.testing.assert_allclose(float(m32.ise), ise_ref, rtol=2e-6)
    np.testing.assert_allclose(float(m32.control_rate_rms), rate_ref, rtol=2e-6)
    assert float(m32.n_rate) == n - 1
    np.testing.assert_allclose(float(m32.ise), float(m64.ise), rtol=1e-3)
    np.testing.assert_array_equal(np.asarray(r32.t), np.arange(n) * s64.dt)
