"""jaxmrac.tuning: constraints, costs (stopped runs keep the cost continuous), gradients against
finite differences and forward mode, one compilation for the whole optimiser loop, errors."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers import loop_copies

import jaxmrac as jm
from jaxmrac.sim import Status
from jaxmrac.tuning import _constraints as C
from jaxmrac.tuning._tune import _Problem


def _problem(system, names, t_final, samples, n, cost=None, layout="vmap", **kw):
    args = dict(constraints=None, bounds=None, mu_bar=None, Q0=None, block=None, devices=None,
                mode="auto")  # fmt: skip
    args.update(kw)
    return _Problem(system, names, t_final, samples, n, 0, cost or jm.tuning.Cost(),
                    args["constraints"], args["bounds"], args["mu_bar"], args["Q0"],
                    args["block"], layout, args["devices"], args["mode"])  # fmt: skip


# --- constraints and aggregates: closed forms


@pytest.mark.parametrize(
    "c, x",
    [
        (C.Log(scale=np.float64(1000.0)), 2500.0),
        (C.Softplus(scale=np.float64(2.0)), 0.3),
        (C.Interval(10.0, 1e4), 1000.0),
        (C.Interval(-1.0, 3.0), 0.5),
        (C.Affine(offset=1.0, scale=2.0), -4.0),
    ],
)
def test_constraint_round_trip(c, x):
    z = c.start(jnp.asarray(x))
    assert np.isfinite(float(z))
    np.testing.assert_allclose(float(c.value(z)), x, rtol=1e-12)


def test_constraints_are_their_closed_forms():
    # the maps themselves (a wrong value() paired with a matching wrong start() would pass the
    # round trip): a log-scaled interval's midpoint is the geometric mean, a linear one's the
    # arithmetic mean; values stay inside; Softplus(s) is s at z = 0, s·softplus(z)/ln 2
    geo = C.Interval(10.0, 1e4)
    assert float(geo.value(jnp.asarray(0.0))) == pytest.approx(np.sqrt(10.0 * 1e4), rel=1e-12)
    assert float(C.Interval(-1.0, 3.0).value(jnp.asarray(0.0))) == pytest.approx(1.0)
    for z in (-40.0, -3.0, 3.0, 40.0):
        assert 10.0 <= float(geo.value(jnp.asarray(z))) <= 1e4
        assert -1.0 <= float(C.Interval(-1.0, 3.0).value(jnp.asarray(z))) <= 3.0
    for z in (-2.0, 0.0, 1.5):
        want = 2.0 * np.log1p(np.exp(z)) / np.log(2.0)
        assert float(C.Softplus(scale=2.0).value(jnp.asarray(z))) == pytest.approx(want, rel=1e-12)
        assert float(C.Log(scale=3.0).value(jnp.asarray(z))) == pytest.approx(3.0 * np.exp(z))
        assert float(C.Affine(offset=1.0, scale=2.0).value(jnp.asarray(z))) == 1.0 + 2.0 * z
    assert float(C.BelowMuBar(fraction=0.99).value(jnp.asarray(0.0), 80.0)) == pytest.approx(39.6)


def test_below_mu_bar_stays_inside():
    c = C.BelowMuBar(fraction=0.99)
    for z in (-30.0, 0.0, 30.0):
        v = float(c.value(jnp.asarray(z), 87.57))
        assert 0 < v < 0.99 * 87.57 + 1e-12
    np.testing.assert_allclose(float(c.value(c.start(85.0, 87.57), 87.57)), 85.0, rtol=1e-12)
    with pytest.raises(ValueError, match="mu_bar"):
        c.start(90.0, 87.57)


def test_cvar_closed_form():
    x = jnp.arange(1.0, 11.0)
    assert float(jm.tuning.cvar(x, 0.8)) == pytest.approx(9.5)  # mean of 9 and 10
    assert float(jm.tuning.cvar(x, 0.0)) == pytest.approx(5.5)  # the mean
    assert float(jm.tuning.cvar(x, 0.95)) == pytest.approx(10.0)  # the max


def test_mu_bar_of_matches_the_scenario():
    # the wing rock at kappa = 8: 87.57 (thesis 87.59), docs/wing_rock.md
    mb = jm.tuning.mu_bar_of(jm.scenarios.wing_rock(mu=85.0))
    assert mb == pytest.approx(87.57, abs=0.01)


# --- the cost of stopped runs: continuous, its AD gradient agrees with a FD moving t_div


def test_stopped_run_cost_gradient_matches_fd_that_moves_t_div():
    # the printed mu = 70 loses the command (Status.error_bound) at 7.9-8.8 s
    system = jm.scenarios.wing_rock(mu=70.0)
    prob = _problem(
        system, ("gamma",), 16.0, {"delta_gain": np.array([1.0, 1.1])}, 2, mode="reverse"
    )
    batch = prob.batch(0, 2)
    vals, keys = batch

    def metrics(z):
        p = dict(vals)
        p["gamma"] = jnp.broadcast_to(prob.values(z)["gamma"], (2,))
        return prob.runner(p, keys).metrics

    cost = jax.jit(lambda z: prob.loss(z, batch)[0])
    naive = jax.jit(lambda z: jnp.mean(metrics(z).ise))
    z0, h = prob.z0, 1e-2
    zp, zm = {"gamma": z0["gamma"] + h}, {"gamma": z0["gamma"] - h}
    mp, mm = metrics(zp), metrics(zm)
    assert np.all(np.asarray(mp.status) == Status.error_bound)
    assert not np.array_equal(np.asarray(mp.t_diverged), np.asarray(mm.t_diverged))  # moved
    fd = float((cost(zp) - cost(zm)) / (2 * h))
    for mode in ("reverse", "forward"):
        prob.mode = mode
        ad = float(jax.jit(prob.value_and_grad)(z0, batch)[2]["gamma"])
        assert abs(ad - fd) < 2e-4 * abs(ad), mode  # (8.1e-5 measured: docs/tuning.md)
    # the truncated ISE is a staircase: there AD and the same FD disagree, even in sign
    ad_n = float(jax.grad(naive)(z0)["gamma"])
    fd_n = float((naive(zp) - naive(zm)) / (2 * h))
    assert abs(ad_n - fd_n) > 0.5 * abs(ad_n) and np.sign(ad_n) != np.sign(fd_n)


def test_cost_of_a_stopped_run_counts_its_remaining_window():
    # hand-made metrics of three 10 s runs (dt = 0.01): bounded; stopped by the error bound at
    # 4 s (its sums cover [0, 4)); by the state bound flagged at 4 s (sums cover [0, 3.99))
    S = Status
    m = jm.sim.Metrics(
        ise=jnp.array([1.0, 2.0, 2.0]), max_abs_error=jnp.zeros(3), max_abs_u=jnp.zeros(3),
        sum_du2=jnp.array([8.0, 2.0, 2.0]), n_rate=jnp.array([999.0, 399.0, 398.0]),
        status=jnp.array([S.ok, S.error_bound, S.state_bound]),
        diverged=jnp.array([False, True, True]), t_diverged=jnp.array([jnp.inf, 4.0, 4.0]),
        extra={},
    )  # fmt: skip
    cost = jm.tuning.Cost(tracking=1.0, rate=1.0)
    t = cost.terms(m, jnp.asarray(0.5), 10.0, 0.01)
    np.testing.assert_allclose(
        np.asarray(t["tracking"]), [0.1, (2.0 + 0.25 * 6.0) / 10.0, (2.0 + 0.25 * 6.01) / 10.0]
    )
    np.testing.assert_allclose(np.asarray(t["rate"]), [8.0 / 1000, 2.0 / 1000, 2.0 / 1000])
    # CVaR over the runs: the worst of three at alpha = 0.7 (ceil(0.3 * 3) = 1)
    per_run = cost.per_run(t)
    assert float(jm.tuning.Cost(aggregate="cvar", alpha=0.7).reduce(per_run)) == pytest.approx(
        float(jnp.max(per_run))
    )
    # every other term, by hand, with a window from t0 = 2 s: the third run now stopped by the
    # error bound at 1 s, before the window (all of its window is priced), and the barrier at
    # level 0.25 priced at (e_b - level)^2 per second after a stop
    m2 = dataclasses.replace(
        m, status=jnp.array([S.ok, S.error_bound, S.error_bound]), t_diverged=jnp.array(
            [jnp.inf, 4.0, 1.0]), extra={"tune_ise": jnp.array([0.5, 1.5, 0.0]),
            "tune_effort": jnp.array([16.0, 4.0, 0.0]), "tune_overshoot": jnp.array([0.1, 0.3, 0.0]),
            "tune_noise": jnp.array([2.0, 1.0, 0.5]), "tune_barrier": jnp.array([0.0, 0.4, 0.0])},
    )  # fmt: skip
    full = jm.tuning.Cost(tracking=1.0, effort=0.5, rate=2.0, overshoot=3.0, noise=4.0,
                          barrier=5.0, t0=2.0, barrier_level=0.25)  # fmt: skip
    t2 = full.terms(m2, jnp.asarray(0.5), 10.0, 0.01, level=0.25)
    rem = np.array([0.0, 6.0, 8.0])  # (the third: the whole window [2, 10])
    hand = {
        "tracking": (np.array([0.5, 1.5, 0.0]) + 0.25 * rem) / 8.0,
        "effort": np.array([16.0, 4.0, 0.0]) / 8.0,
        "rate": np.array([8.0, 2.0, 2.0]) / 1000,
        "overshoot": np.array([0.1, 0.3, 0.0]),
        "noise": np.array([2.0, 1.0, 0.5]),
        "barrier": (np.array([0.0, 0.4, 0.0]) + 0.0625 * rem) / 8.0,
    }
    assert set(t2) == set(hand)
    for k, v in hand.items():
        np.testing.assert_allclose(np.asarray(t2[k]), v, rtol=1e-14, err_msg=k)
    weights = dict(tracking=1.0, effort=0.5, rate=2.0, overshoot=3.0, noise=4.0, barrier=5.0)
    np.testing.assert_allclose(np.asarray(full.per_run(t2)),
                               sum(w * hand[k] for k, w in weights.items()), rtol=1e-14)  # fmt: skip
    # CVaR at alpha = 0.5 of three runs: the mean of the worst ceil(1.5) = 2
    x = jnp.array([3.0, 1.0, 2.0])
    assert float(jm.tuning.Cost(aggregate="cvar", alpha=0.5).reduce(x)) == pytest.approx(2.5)
    assert float(jm.tuning.Cost().reduce(x)) == pytest.approx(2.0)


# --- gradients: reverse mode against central differences and forward mode, per tuned name


@pytest.fixture(scope="module")
def wing_rock_problems():
    system = jm.scenarios.wing_rock(mu=85.0)
    cost = jm.tuning.Cost(tracking=1.0, rate=1e-3, t0=1.0)
    samples = {"delta_gain": np.array([0.9, 1.1])}
    probs = {m: _problem(system, ("gamma", "sigma", "mu"), 4.0, samples, 2, cost, mode=m)
             for m in ("forward", "reverse")}  # fmt: skip
    return probs, probs["reverse"].batch(0, 2)


@pytest.mark.parametrize("mode", ["forward", "reverse"])
def test_gradient_matches_central_differences_for_each_name(wing_rock_problems, mode):
    probs, batch = wing_rock_problems
    prob = probs[mode]
    f = jax.jit(lambda z: prob.loss(z, batch)[0])
    value, _, g = jax.jit(prob.value_and_grad)(prob.z0, batch)
    assert float(value) == pytest.approx(float(f(prob.z0)), rel=1e-12)
    for k in prob.names:
        h = 1e-4
        zp = dict(prob.z0, **{k: prob.z0[k] + h})
        zm = dict(prob.z0, **{k: prob.z0[k] - h})
        fd = float((f(zp) - f(zm)) / (2 * h))
        assert float(g[k]) == pytest.approx(fd, rel=1e-4, abs=1e-9), k
        assert abs(fd) > 1e-8, k  # the name moves the cost


def test_forward_mode_matches_reverse_mode(wing_rock_problems):
    probs, batch = wing_rock_problems
    _, _, gf = jax.jit(probs["forward"].value_and_grad)(probs["forward"].z0, batch)
    _, _, gr = jax.jit(probs["reverse"].value_and_grad)(probs["reverse"].z0, batch)
    for k in gf:
        np.testing.assert_allclose(float(gf[k]), float(gr[k]), rtol=1e-9)
    # and one directional derivative by jax.jvp against the reverse gradient
    prob = probs["reverse"]
    t = {k: jnp.asarray(0.3 + i) for i, k in enumerate(prob.names)}
    _, jvp = jax.jvp(lambda z: prob.loss(z, batch)[0], (prob.z0,), (t,))
    np.testing.assert_allclose(float(jvp), sum(float(gr[k] * t[k]) for k in prob.names),
                               rtol=1e-9)  # fmt: skip


def test_forward_mode_writes_the_delay_line_in_place(wing_rock_problems):
    # the tangent ring (91 slots for the wing rock) is not copied per step (`jaxmrac.ops.after`:
    # the copies were more than half of a forward-mode gradient's time)
    probs, batch = wing_rock_problems
    n_buf = probs["forward"].system.adaptive.delay_line.n_buf

    def ring_copies():
        prob = probs["forward"]
        hlo = jax.jit(prob.value_and_grad).lower(prob.z0, batch).compile().as_text()
        # the tangent ring is there: (3 tangents, ..., its slots, ...)
        assert re.search(rf"f64\[3,[\d,]*\b{n_buf}\b", hlo)
        return [s for s in loop_copies(hlo) if f"[{n_buf}," in s or f",{n_buf}," in s]

    assert not ring_copies()
    # and the check sees the copies where the kernel does not tie the record (jax 0.10.2)
    # (traces are cached: cleared so that the kernel is traced with the plain identity, and
    # again so that no later test reuses that trace)
    with pytest.MonkeyPatch().context() as m:
        m.setattr("jaxmrac.sim._kernel.after", lambda x, dep: x)
        jax.clear_caches()
        try:
            assert ring_copies()
        finally:
            jax.clear_caches()


def _fd_check(prob, batch, h=1e-4):
    """Each name's gradient (the problem's mode) against a central difference."""
    f = jax.jit(lambda z: prob.loss(z, batch)[0])
    _, _, g = jax.jit(prob.value_and_grad)(prob.z0, batch)
    for k in prob.names:
        zp = dict(prob.z0, **{k: prob.z0[k] + h})
        zm = dict(prob.z0, **{k: prob.z0[k] - h})
        fd = float((f(zp) - f(zm)) / (2 * h))
        assert float(g[k]) == pytest.approx(fd, rel=1e-4, abs=1e-9), k
        assert abs(fd) > 1e-8, k


def test_gradient_in_the_filter_time_constant_tau_matches_central_differences():
    """τ of the filtered law (3.2) on a noisy wing rock, reverse mode through the filter."""
    import equinox as eqx

    from jaxmrac.control.error import FilteredError

    base = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    system = eqx.tree_at(lambda s: s.adaptive.error, base,
                         FilteredError(base.adaptive.error, 0.05))  # fmt: skip
    cost = jm.tuning.Cost(tracking=1.0, t0=1.0)
    prob = _problem(system, ("tau", "gamma"), 4.0, {"delta_gain": np.array([0.9, 1.1])}, 2,
                    cost, mode="reverse")  # fmt: skip
    _fd_check(prob, prob.batch(0, 2))


def test_gradient_in_the_chapter_4_gains_matches_central_differences_in_the_default_layout():
    """gamma_W2, sigma_W2 (4.19) and gamma_d (4.20) of the Chapter 4 spacecraft under input
    uncertainty, forward mode in the layout `tune` picks by default (batch-trailing)."""
    system = jm.scenarios.spacecraft(4)
    lams = np.array([[1.2, 0.6, 1.2], [0.8, 1.3, 0.9]])
    prob = _problem(system, ("gamma_W2", "sigma_W2", "gamma_d"), 2.0, {"Lambda": lams}, 2,
                    jm.tuning.Cost(tracking=1.0), layout="auto", mode="forward")  # fmt: skip
    batch = prob.batch(0, 2)
    _fd_check(prob, batch)
    assert prob.forward_runner(2, prob.runner_layout).layout == "trailing"


def test_held_out_runs_are_fresh_and_given_values_cannot_be_held_out():
    system = jm.scenarios.wing_rock(mu=85.0)
    prob = _problem(system, ("gamma",), 1.0, {"delta_gain": jm.montecarlo.uniform(0.8, 1.2)}, 4)
    train = prob.batch(0, 4)[0]["delta_gain"]
    held = prob.batch(0 + jm.tuning._tune.VALIDATION_SEED_OFFSET, 4, held_out=True)[0]
    assert not np.any(np.isin(np.asarray(train), np.asarray(held["delta_gain"])))
    fixed = _problem(system, ("gamma",), 1.0, {"delta_gain": np.array([0.9, 1.0, 1.1, 1.2])}, 4)
    with pytest.raises(ValueError, match="which a held-out set would repeat"):
        fixed.batch(1, 4, held_out=True)


def test_observer_speed_kappa_is_tuned_through_the_differentiable_design():
    """κ of §2.4 as a `Design` setting L(κ): at κ = 10 it gives the thesis' printed
    L = [20.9762, 200]; μ stays below μ̄(L(κ)) computed independently by the NumPy design; the
    gradient (forward mode, through Ackermann and mu_bar_jax) matches central differences."""
    system = jm.scenarios.wing_rock(mu=85.0)
    kappa = jm.scenarios.wing_rock_observer_speed(8.0)
    cost = jm.tuning.Cost(tracking=1.0, t0=1.0)
    prob = _problem(system, (kappa, "mu"), 4.0, {"delta_gain": np.array([0.9, 1.1])}, 2, cost)
    assert prob.mode == "forward"
    np.testing.assert_allclose(np.ravel(prob.system_values({"kappa": 10.0})["L"]),
                               [20.9762, 200.0], atol=1e-4)  # fmt: skip
    z = dict(prob.z0, kappa=prob.constraints["kappa"].start(np.float64(10.0)))
    values = prob.values_of(z)
    d10 = jm.scenarios.wing_rock_design(10.0)
    mb10 = jm.design.mu_bar(d10["A"] - d10["L"] @ d10["C"], d10["B"], d10["C"], np.eye(2))
    assert float(values["kappa"]) == pytest.approx(10.0)
    assert float(values["mu"]) < mb10 and mb10 != pytest.approx(prob.mu_bar, rel=1e-3)
    # (mu_bar_jax and the NumPy mu_bar agree to their search tolerances)
    assert float(values["mu"]) / mb10 == pytest.approx(85.0 / prob.mu_bar, rel=1e-6)
    _fd_check(prob, prob.batch(0, 2))
    with pytest.raises(ValueError, match="start the design at the value"):
        _problem(system, (jm.scenarios.wing_rock_observer_speed(10.0), "mu"), 4.0, None, 1)
    with pytest.raises(ValueError, match="wing_rock_observer_speed"):
        _problem(system, ("kappa", "mu"), 4.0, None, 1)
    with pytest.raises(ValueError, match="tuned, sampled or set"):
        _problem(system, (kappa, "L"), 4.0, None, 1)
    with pytest.warns(RuntimeWarning, match="nothing keeps mu below"):
        _problem(system, (kappa,), 4.0, None, 1)
    bounded = _problem(system, (kappa, "mu"), 4.0, None, 1, bounds={kappa: (4.0, 12.0)})
    assert bounded.constraints["kappa"] == C.Interval(4.0, 12.0)


# --- the tuning loop


def test_tune_compiles_once_and_lowers_the_cost():
    compiles = []

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(event)

    seen = []
    jax.monitoring.register_event_duration_secs_listener(listen)
    s = jm.scenarios.wing_rock(mu=85.0)
    samples = {"delta_gain": jm.montecarlo.uniform(0.8, 1.2)}
    try:
        res = jm.tuning.tune(
            s, ("gamma", "mu"), t_final=4.0, samples=samples, n=4, steps=6,
            validation=4, validate_every=100, progress=False,
            callback=lambda i, v, c: seen.append((i, len(compiles))),
        )  # fmt: skip
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    # every compilation happens before or during the first step
    assert [c for _, c in seen[1:]] == [seen[0][1]] * (len(seen) - 1)
    h = res.history
    assert h["cost"].shape == (6,) and np.all(h["finite"])
    assert h["cost"][-1] < h["cost"][0]
    assert list(h["validation_step"]) == [0, 6]
    assert set(res.report) == {"initial", "tuned"}
    # the tuned system carries the tuned values; the last iterate is reported
    p = res.system.parameters()
    for k in ("gamma", "mu"):
        np.testing.assert_allclose(np.asarray(p[k]), res.values[k])
    assert res.values["mu"] < jm.tuning.mu_bar_of(res.system)
    assert res.report["tuned"]["values"]["gamma"] == pytest.approx(float(res.values["gamma"]))
    assert "held-out" in str(res)
    fig = res.plot()  # the values' axes carry the units the system gives (μ's: none)
    assert [a.get_ylabel() for a in fig.axes] == ["cost (–)", "gamma", "mu"]
    # the curves end at the returned last iterate (step 6, after the history's 0-5), whose
    # training cost is the forward cost of the tuned system on the training runs
    last = res.settings["last_point"]
    assert last["step"] == 6
    assert fig.axes[0].lines[0].get_xdata().tolist() == list(range(7))
    assert fig.axes[0].lines[0].get_ydata()[-1] == last["cost"]
    assert fig.axes[1].lines[0].get_ydata()[-1] == pytest.approx(last["values"]["gamma"])
    last_system = s.replace(**last["values"])
    again = jm.tuning.evaluate({"last": last_system}, t_final=4.0, samples=samples, n=4,
                               held_out=False)  # fmt: skip
    assert again["last"]["cost"] == pytest.approx(last["cost"], rel=1e-9)
    # the public held-out evaluation finds the names the arms differ in and gives tune's
    # report on the same runs (to rounding: tune's mu is a sigmoid of its variable)
    rep = jm.tuning.evaluate({"initial": s, "tuned": res}, t_final=4.0, samples=samples, n=4)
    for arm in ("initial", "tuned"):
        for k in ("cost", "stopped", "mean_ise_bounded", "control_rate_rms"):
            assert rep[arm][k] == pytest.approx(res.report[arm][k], rel=1e-12), (arm, k)
        np.testing.assert_allclose(rep[arm]["per_run_cost"], res.report[arm]["per_run_cost"],
                                   rtol=1e-12)  # fmt: skip
    assert set(rep["tuned"]["values"]) == {"gamma", "mu"}  # (gamma, not its alias gamma_W1)
    ev = jm.tuning.Evaluator(s, ("gamma", "mu"), t_final=4.0, samples=samples, n=4)
    tuned = {k: float(v) for k, v in res.values.items()}
    assert ev.cost(tuned) == ev.cost(res) == pytest.approx(rep["tuned"]["cost"], rel=1e-12)
    # against a plain loop of single runs over the held-out draws (no noise: no keys)
    assert ev.keys is None and ev.draws["delta_gain"].shape == (4,)
    one = [float(jm.simulate(res.system.replace(delta_gain=g), 4.0, save=False).metrics.ise)
           for g in ev.draws["delta_gain"]]  # fmt: skip
    np.testing.assert_allclose(rep["tuned"]["ise"], one, rtol=1e-5)
    assert not np.allclose(ev.draws["delta_gain"], ev.draws["delta_gain"][0])


def test_optimizers_that_use_the_cost_get_it():
    """L-BFGS (its line search calls value_fn) runs in the compiled step and lowers the cost
    of the fixed training batch; a transformation that reads `value` gets the step's cost."""
    import optax

    system = jm.scenarios.wing_rock(mu=85.0)
    kw = dict(t_final=2.0, samples={"delta_gain": np.array([0.9, 1.1])}, n=2, validation=0,
              progress=False)  # fmt: skip
    res = jm.tuning.tune(system, ("gamma",), steps=3, optimizer=optax.lbfgs(), **kw)
    h = res.history["cost"]
    assert np.all(np.diff(h) <= 0) and h[-1] < h[0]

    def step_by_the_cost():  # an update of +cost in z: which value arrives is visible
        def update(updates, state, params=None, *, value, **extra):
            return jax.tree_util.tree_map(lambda g: jnp.full_like(g, value), updates), state

        return optax.GradientTransformationExtraArgs(lambda p: optax.EmptyState(), update)

    res = jm.tuning.tune(system, ("gamma",), steps=2, optimizer=step_by_the_cost(), **kw)
    h = res.history  # gamma = 1000 exp(z), z0 = 0, z1 = cost at step 0
    assert h["value_gamma"][1] == pytest.approx(1000.0 * np.exp(h["cost"][0]), rel=1e-12)


def test_tune_keeps_the_point_of_lowest_training_cost():
    """Gradient *ascent* (sgd with a negative rate) makes every step worse: keep="best" returns
    the start (step 0), keep="last" the last iterate, whose training cost is the highest."""
    import optax

    kw = dict(t_final=2.0, samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)}, n=2, validation=2,
              steps=3, optimizer=optax.sgd(-2.0), progress=False)  # fmt: skip
    system = jm.scenarios.wing_rock(mu=85.0)
    best = jm.tuning.tune(system, ("gamma",), **kw)
    last = jm.tuning.tune(system, ("gamma",), keep="last", **kw)
    h = best.history["cost"]
    assert np.all(np.diff(h) > 0)  # uphill all the way
    assert best.settings["kept_step"] == 0 and last.settings["kept_step"] == 3
    assert float(best.values["gamma"]) == pytest.approx(1000.0, rel=1e-12)  # the start
    g = np.asarray(last.history["value_gamma"], dtype=float)
    assert (float(last.values["gamma"]) - g[-1]) * (g[-1] - g[0]) > 0  # one step further on
    assert best.report["tuned"]["cost"] == pytest.approx(best.report["initial"]["cost"])
    assert last.report["tuned"]["cost"] > last.report["initial"]["cost"]
    assert list(best.history["validation_step"]) == [0, 3]  # the held-out curve: the path
    assert best.settings["last_step"] == 3
    assert "lowest training cost, step 0" in str(best)
    with pytest.raises(ValueError, match="keep must be one of"):
        jm.tuning.tune(system, ("gamma",), keep="worst", **kw)


def test_tune_keeps_the_best_point_of_the_path_and_the_last_iterate():
    """A scripted path (the gradient ignored) up and down in gamma: `keep="best"` returns the
    point of lowest training cost among the steps' points and the last iterate, whose costs a
    longer run of the same path gives."""
    import optax

    moves = jnp.asarray([0.5, 0.5, -1.0, -1.0, 0.0])

    def scripted():  # z += moves[i] at step i
        def update(g, i, params=None, **extra):
            return jax.tree_util.tree_map(lambda x: jnp.full_like(x, moves[i]), g), i + 1

        return optax.GradientTransformationExtraArgs(lambda p: jnp.zeros((), int), update)

    system = jm.scenarios.wing_rock(mu=85.0)
    kw = dict(t_final=2.0, samples={"delta_gain": np.array([0.9, 1.1])}, n=2, validation=0,
              progress=False)  # fmt: skip
    path = jm.tuning.tune(system, ("gamma",), steps=5, optimizer=scripted(), keep="last", **kw)
    costs, gammas = path.history["cost"], np.ravel(path.history["value_gamma"])
    np.testing.assert_allclose(gammas, 1000.0 * np.exp(np.cumsum([0.0, 0.5, 0.5, -1.0, -1.0])))
    for steps in (3, 4):  # the last iterate is the point of step `steps` of the longer path
        res = jm.tuning.tune(system, ("gamma",), steps=steps, optimizer=scripted(), **kw)
        best = int(np.argmin(costs[: steps + 1]))
        assert res.settings["kept_step"] == best and res.settings["last_step"] == steps
        assert float(res.values["gamma"]) == pytest.approx(gammas[best], rel=1e-12)


def test_tune_errors_before_tracing():
    s = jm.scenarios.wing_rock(mu=85.0)
    kw = dict(t_final=2.0, n=2, steps=1, progress=False)
    with pytest.raises(ValueError, match="unknown parameter"):
        jm.tuning.tune(s, ("gama",), **kw)
    with pytest.raises(ValueError, match="progress must be True or False"):
        jm.tuning.tune(s, ("gamma",), **{**kw, "progress": "no"})
    with pytest.raises(ValueError, match="progress must be True or False"):
        jm.tuning.random_search(s, {"gamma": (1.0, 2.0)}, t_final=2.0, budget=2, n=2,
                                progress="no")  # fmt: skip
    with pytest.raises(ValueError, match="both sampled and tuned"):
        jm.tuning.tune(s, ("gamma",), samples={"gamma": jm.montecarlo.uniform(1, 2)}, **kw)
    with pytest.raises(ValueError, match="t0"):
        jm.tuning.tune(s, ("gamma",), cost=jm.tuning.Cost(t0=5.0), **kw)
    with pytest.raises(ValueError, match="stop_rate"):
        jm.tuning.tune(s.replace(error_bound=jnp.inf), ("gamma",), **kw)
    with pytest.raises(ValueError, match="mu_bar"):
        jm.tuning.tune(jm.scenarios.wing_rock(mu=86.0), ("mu",), mu_bar=80.0, **kw)
    with pytest.raises(ValueError, match="whole number"):
        jm.tuning.tune(s, ("gamma",), **dict(kw, t_final=2.0001))
    with pytest.raises(ValueError, match="aggregate"):
        jm.tuning.Cost(aggregate="median")
    for empty in ((), set(), {}, np.array([])):
        with pytest.raises(ValueError, match="params must name at least one parameter"):
            jm.tuning.tune(s, empty, **kw)
    with pytest.raises(ValueError, match=r"constraints\['gamma'\] is BelowMuBar"):
        jm.tuning.tune(s, ("gamma",), constraints={"gamma": jm.tuning.BelowMuBar()}, **kw)
    with pytest.raises(ValueError, match="Q0 must be a matrix of numbers"):
        jm.tuning.tune(s, ("mu",), Q0="eye", **kw)
    with pytest.raises(ValueError, match="Q0 must be a matrix of numbers"):
        jm.tuning.mu_bar_of(s, Q0="eye")
    with pytest.raises(ValueError, match="Cost needs a weight above 0"):
        jm.tuning.Cost(tracking=0.0)
    with pytest.raises(ValueError, match="barrier_level=5 must be below the system's error_bound"):
        jm.tuning.tune(s, ("gamma",), cost=jm.tuning.Cost(barrier=1.0, barrier_level=5.0), **kw)
    # each argument is named, before anything is traced
    with pytest.raises(ValueError, match=r"gamma \(params\) and gamma_W1 \(params\) name the "
                                         "same value of the loop: give it once"):  # fmt: skip
        jm.tuning.tune(s, ("gamma", "gamma_W1"), **kw)
    with pytest.raises(ValueError, match="tracking must be a real number"):
        jm.tuning.Cost(tracking="1")
    with pytest.raises(ValueError, match="noise_cutoff_hz must be a finite number > 0"):
        jm.tuning.Cost(noise=1.0, noise_cutoff_hz=-1.0)
    with pytest.raises(ValueError, match=r"Cost noise_signal must be one of \['y', .*got 'foo'"):
        jm.tuning.Cost(noise=1.0, noise_signal="foo")
    with pytest.raises(ValueError, match="below the Nyquist frequency 100 Hz"):
        jm.tuning.tune(s, ("gamma",), cost=jm.tuning.Cost(noise=1.0, noise_cutoff_hz=150.0),
                       **kw)  # fmt: skip
    with pytest.raises(ValueError, match="the bounds of gamma must be a pair"):
        jm.tuning.tune(s, ("gamma",), bounds={"gamma": (10.0,)}, **kw)
    prob = _problem(s, ("gamma",), 2.0, None, 2, bounds={"gamma": np.array([10.0, 2e3])})
    assert (prob.constraints["gamma"].lo, prob.constraints["gamma"].hi) == (10.0, 2e3)
    with pytest.raises(ValueError, match=r"reach below its range \(gamma >= 0\)"):
        jm.tuning.tune(s, ("gamma",), bounds={"gamma": (-10.0, 2000.0)}, **kw)
    with pytest.raises(ValueError, match="give bounds that contain it"):
        jm.tuning.random_search(s, {"mu": (86.0, 87.0)}, t_final=2.0, budget=2, n=2)
    with pytest.raises(
        ValueError, match=r"the bounds of mu reach 200, at or above mu_bar = 87\.568"
    ):
        jm.tuning.random_search(s, {"mu": (1.0, 200.0)}, t_final=2.0, budget=2, n=2)
    with pytest.raises(ValueError, match=r"the bounds of mu reach 500, at or above mu_bar"):
        jm.tuning.tune(s, ("mu",), bounds={"mu": (1.0, 500.0)}, **kw)
    with pytest.raises(ValueError, match="mu_bar must be a finite number > 0"):
        jm.tuning.tune(s, ("mu",), mu_bar=-1.0, **kw)
    with pytest.warns(RuntimeWarning, match=r"above the mu_bar of the system's design .*87\.5"):
        _problem(s, ("mu",), 2.0, None, 2, mu_bar=1e9)  # (87.57 with Q0 = I)
    with pytest.raises(ValueError, match="optimizer must be an optax transformation"):
        jm.tuning.tune(s, ("gamma",), optimizer=optax.adam, **kw)
    with pytest.raises(ValueError, match="callback must be a function"):
        jm.tuning.tune(s, ("gamma",), callback=3, **kw)
    with pytest.raises(ValueError, match="params must be a name"):
        jm.tuning.tune(s, None, **kw)
    with pytest.raises(ValueError, match="constraints must be a dict"):
        jm.tuning.tune(s, ("gamma",), constraints=[C.Log()], **kw)
    with pytest.raises(ValueError, match="Affine needs a nonzero scale"):
        jm.tuning.tune(s, ("gamma",), constraints={"gamma": C.Affine(0.0, 0.0)}, **kw)
    with pytest.raises(ValueError, match=r"constraints\['mu'\] is Affine, which lets mu"):
        jm.tuning.tune(s, ("mu",), constraints={"mu": C.Affine()}, **kw)
    with pytest.warns(RuntimeWarning, match=r"constraints\['gamma'\] is Affine, which lets"):
        _problem(s, ("gamma",), 2.0, None, 2, constraints={"gamma": C.Affine()})  # gamma >= 0
    for bad in ("10", True):  # (float() would take both)
        with pytest.raises(ValueError, match="Design 'kappa': value must be a real number"):
            jm.tuning.Design("kappa", bad, lambda k: {"gamma": k})
    with pytest.raises(ValueError, match="Log scale must be a number"):
        jm.tuning.tune(s, ("gamma",), constraints={"gamma": C.Log("1")}, **kw)
    with pytest.raises(ValueError, match="Interval lo must be a real number"):
        C.Interval("a", 2.0)
    with pytest.raises(ValueError, match=r"alpha must be in \[0, 1\)"):
        jm.tuning.cvar(jnp.arange(4.0), 2.0)
    with pytest.raises(ValueError, match="cvar of no values"):
        jm.tuning.cvar(jnp.zeros(0), 0.5)
    with pytest.raises(ValueError, match="format_report takes"):
        jm.tuning.format_report({"cost": 1.0, "stopped_ci": (0, 1)})


def test_evaluator_study_is_a_montecarlo_study_of_its_draws():
    s = jm.scenarios.wing_rock(mu=85.0)
    ev = jm.tuning.Evaluator(s, ("gamma",), t_final=2.0, n=4,
                             samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)})  # fmt: skip
    a, b = ev.study(s), ev.study({"gamma": 3000.0})
    ref = jm.montecarlo.run(s, {"delta_gain": ev.draws["delta_gain"]}, 2.0, progress=False)
    for k in jm.montecarlo.METRICS:
        np.testing.assert_allclose(a.metrics[k], ref.metrics[k], rtol=1e-12, err_msg=k)
    np.testing.assert_allclose(a.metrics["cost"], ev(s)["per_run_cost"], rtol=1e-12)
    c = jm.montecarlo.compare({"thesis": a, "gamma 3000": b})  # paired: the same runs
    assert "gamma 3000" in str(c) and b.settings["values"] == {"gamma": 3000.0}
    with pytest.raises(ValueError, match="not run on the same samples"):
        jm.montecarlo.compare({"thesis": a, "montecarlo": ref})  # (its own seed's keys)
    assert a.units == ref.units  # as montecarlo.run's: the system's units
    assert a.units["delta_gain"] == "–" and "cost" not in a.units


def test_evaluation_errors_before_tracing():
    s = jm.scenarios.wing_rock(mu=85.0)
    kw = dict(t_final=2.0, n=2, samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)})
    ev = jm.tuning.Evaluator(s, ("gamma",), **kw)
    with pytest.raises(ValueError, match=r"\['sigma'\] are not among the evaluator's params"):
        ev({"sigma": 1.0})
    with pytest.raises(ValueError, match=r"differs from the evaluator's in \['sigma'\]"):
        ev(s.replace(sigma=1e-3))
    with pytest.raises(ValueError, match="gamma must be a finite number >= 0"):
        ev({"gamma": -1.0})
    with pytest.raises(ValueError, match="must have shape"):
        ev({"gamma": np.ones(2)})
    with pytest.raises(ValueError, match="not one loop"):
        jm.tuning.evaluate({"a": s, "b": jm.scenarios.spacecraft(chapter=2)}, t_final=2.0)
    with pytest.raises(ValueError, match="non-empty dict"):
        jm.tuning.evaluate([s], t_final=2.0)
    with pytest.raises(ValueError, match="would repeat.*or held_out=False"):  # given values
        jm.tuning.Evaluator(s, t_final=2.0, n=2, samples={"delta_gain": np.array([0.9, 1.1])})
    with pytest.raises(ValueError, match=r"gamma \(params\) and gamma_W1 \(params\) name the"):
        jm.tuning.Evaluator(s, ("gamma", "gamma_W1"), **kw)
    with pytest.raises(ValueError, match=r"Lambda \(params\) and d0 \(samples\) name the same"):
        jm.tuning.evaluate({"a": s, "b": s.replace(Lambda=1.1 * s.plant.d0)},
                           **dict(kw, samples={"d0": jm.montecarlo.uniform(0.8, 1.2)}))  # fmt: skip
    with pytest.raises(ValueError, match="seed must be a non-negative int"):
        jm.tuning.Evaluator(s, **dict(kw, seed=None))
    # every arm is checked before any runs, and priced alike: an infinite error_bound has no
    # price for a stopped run, and the barrier's default level would differ between arms
    with pytest.raises(ValueError, match="no finite error_bound"):
        jm.tuning.evaluate({"a": s, "b": s.replace(error_bound=np.inf)}, **kw)
    eb = float(s.error_bound)
    with pytest.raises(ValueError, match="barrier_level"):
        jm.tuning.evaluate({"a": s, "b": s.replace(error_bound=2 * eb)},
                           **dict(kw, cost=jm.tuning.Cost(barrier=1.0)))  # fmt: skip
    with pytest.raises(ValueError, match="devices must be a list of jax devices"):
        jm.tuning.Evaluator(s, **dict(kw, devices="cpu"))
    # ... but they can be the training runs
    ev = jm.tuning.Evaluator(s, t_final=2.0, n=2, held_out=False,
                             samples={"delta_gain": np.array([0.9, 1.1])})  # fmt: skip
    np.testing.assert_array_equal(ev.draws["delta_gain"], [0.9, 1.1])
    # mu = inf switches the mu-term off: a value, also in the first arm (whose values the
    # runner starts from); the order of the arms changes nothing
    ab = jm.tuning.evaluate({"off": s.replace(mu=np.inf), "on": s}, **kw)
    ba = jm.tuning.evaluate({"on": s, "off": s.replace(mu=np.inf)}, **kw)
    assert ab["off"]["values"]["mu"] == np.inf and ab["off"]["cost"] != ab["on"]["cost"]
    assert [ab[k]["cost"] for k in ("off", "on")] == [ba[k]["cost"] for k in ("off", "on")]


def test_tuning_the_observer_keeps_mu_below_the_current_mu_bar():
    # L tuned with mu: mu_bar follows the observer (mu_bar_jax in every step)
    s = jm.scenarios.wing_rock(mu=85.0)
    res = jm.tuning.tune(s, ("L", "mu"), t_final=2.0, n=2, steps=3, validation=0,
                         progress=False)  # fmt: skip
    assert np.all(res.history["finite"])
    assert not np.allclose(res.values["L"], np.asarray(s.parameters()["L"]))
    mb = jm.tuning.mu_bar_of(res.system)
    assert mb != pytest.approx(jm.tuning.mu_bar_of(s), rel=1e-3)  # the design moved
    assert 0 < float(res.values["mu"]) < mb


def test_a_step_out_of_the_design_space_stops_at_the_point_before():
    # an "optimiser" that moves every variable by -2 per step: L = L0 (1 - 2k) leaves the gains
    # for which A - LC is Hurwitz at the first step, where mu_bar (and the cost) do not exist
    import optax

    jump = optax.GradientTransformation(
        lambda p: optax.EmptyState(),
        lambda g, s, p=None: (jax.tree_util.tree_map(lambda x: -2.0 * jnp.ones_like(x), g), s),
    )
    s = jm.scenarios.wing_rock(mu=85.0)
    with pytest.warns(RuntimeWarning, match="not finite"):
        res = jm.tuning.tune(s, ("L", "mu"), t_final=1.0, n=2, steps=4, validation=0,
                             progress=False, optimizer=jump)  # fmt: skip
    assert res.settings["stopped_at"] == 1
    assert list(res.history["finite"]) == [True, False]
    np.testing.assert_allclose(res.values["L"], np.asarray(s.parameters()["L"]))  # the start
    assert np.isfinite(float(res.values["mu"]))
    # an optimiser whose step is NaN: the gains it gives are not finite, which no cost can
    # price (a NaN gamma would otherwise run as "every run stopped"): the same stop
    nan = optax.GradientTransformation(
        lambda p: optax.EmptyState(),
        lambda g, s, p=None: (jax.tree_util.tree_map(lambda x: jnp.full_like(x, jnp.nan), g), s),
    )
    for keep, steps, where in (("best", 3, "step 1"), ("last", 3, "step 1"),
                               ("last", 1, r"the point after the last step \(1\)")):  # fmt: skip
        with pytest.warns(RuntimeWarning, match=f"stopped at {where}: the optimiser's update"):
            res = jm.tuning.tune(s, ("gamma",), t_final=1.0, n=2, steps=steps, validation=0,
                                 progress=False, optimizer=nan, keep=keep)  # fmt: skip
        assert res.settings["stopped_at"] == 1 and float(res.values["gamma"]) == 1000.0


def test_streaming_cost_metrics_match_the_histories():
    # IntegralSquare, ExcessSquare and HighPassPower against sums over the saved samples
    system = jm.scenarios.wing_rock(mu=85.0)
    dt, t0, level = system.dt, 0.5, 0.05
    metrics = {
        "eff": jm.sim.metrics.IntegralSquare("u", t0=t0),
        "exc": jm.sim.metrics.ExcessSquare(level, t0=t0),
        "hp": jm.tuning._costs.HighPassPower("u", 5.0),
        "hp_rms": jm.sim.metrics.HighPassRMS("u", 5.0),
    }
    res = jm.simulate(system, 2.0, metrics=metrics)
    t = np.asarray(res.t)
    after = t >= t0 - 1e-12
    u = np.asarray(res.u)
    e = np.max(np.abs(np.asarray(res.y_r) - np.asarray(res.y_m)), axis=1)
    np.testing.assert_allclose(float(res.metrics["eff"]), dt * np.sum(u[after] ** 2), rtol=1e-12)
    exc = dt * np.sum(np.maximum(e[after] - level, 0.0) ** 2)
    assert exc > 0
    np.testing.assert_allclose(float(res.metrics["exc"]), exc, rtol=1e-12)
    np.testing.assert_allclose(float(res.metrics["hp"]), float(res.metrics["hp_rms"]) ** 2,
                               rtol=1e-12)  # fmt: skip


def test_mu_stays_below_the_mu_bar_of_a_tuned_output_map():
    # mu_bar of (2.24) moves with M (C_e = M C) as with L: every step bounds mu by the mu_bar
    # of its own M; an optimiser that pushes every variable up drives mu to that edge
    s = jm.scenarios.wing_rock(mu=85.0)
    up = optax.GradientTransformation(
        lambda p: optax.EmptyState(),
        lambda g, st, p=None: (jax.tree_util.tree_map(lambda x: jnp.full_like(x, 2.0), g), st),
    )
    r = jm.tuning.tune(s, ("M", "mu"), t_final=0.5, n=2, steps=2, validation=0, keep="last",
                       optimizer=up, progress=False)  # fmt: skip
    M = float(np.ravel(r.values["M"])[0])
    mb = jm.tuning.mu_bar_of(r.system)
    assert M > 1.5 and mb < 87.0  # (87.57 at M = 1: the bound moved)
    assert 0.9 * mb < float(r.values["mu"]) < mb
    assert r.settings["mu_bar_tuned"] == pytest.approx(mb, rel=1e-9)
    with pytest.warns(RuntimeWarning, match="which replace BelowMuBar"):
        jm.tuning.tune(s, ("M", "mu"), t_final=0.5, n=2, steps=0, validation=0,
                       bounds={"mu": (1.0, 86.0)}, progress=False)  # fmt: skip


def test_random_search_keeps_the_best_candidate_of_its_budget():
    s = jm.scenarios.wing_rock(mu=85.0)
    kappa = jm.scenarios.wing_rock_observer_speed(8.0)  # a design is searched like a name
    ranges = {"gamma": (100.0, 5000.0), "mu": (10.0, 87.0), kappa: (6.0, 10.0)}
    rs = jm.tuning.random_search(s, ranges, t_final=1.0, budget=6, n=2, progress=False,
                                 samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)},
                                 validation=2)  # fmt: skip
    costs = rs.history["cost"]
    assert costs.shape == (3,)  # budget 6 forward runs = 3 candidates of 2 runs
    best = int(np.argmin(costs))
    for k, (lo, hi) in ranges.items():
        k = getattr(k, "name", k)
        assert lo < float(rs.values[k]) < hi
        assert float(rs.values[k]) == pytest.approx(float(rs.history[f"value_{k}"][best]))
    k = float(rs.values["kappa"])  # the result system carries the L of the kappa found
    np.testing.assert_allclose(np.ravel(rs.system.observer.L), [2.09762 * k, 2 * k * k], rtol=1e-5)
    assert float(rs.initial["kappa"]) == pytest.approx(8.0)
    assert set(rs.report) == {"initial", "tuned"}
    assert str(rs).startswith("searched gamma, mu, kappa over 3 candidates")
    # every candidate below the mu_bar of its own observer (Lemma 2.2.1; drawn again if not)
    for kv, mu in zip(rs.history["value_kappa"], rs.history["value_mu"]):
        L = np.asarray(kappa.parameters(float(kv))["L"])
        assert mu < jm.tuning.mu_bar_of(s.replace(L=L))


def test_forward_mode_tuning_on_two_devices(tmp_path):
    # the batch sharded over 2 host devices (as `configure_cpu` sets up on the 2-core CI
    # machine), gradients by jit(jacfwd): equal to the 1-device run of this process
    import subprocess
    import sys

    code = """
import jaxmrac as jm
jm.configure_cpu(n_devices=2)
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
assert len(jax.devices()) == 2
r = jm.tuning.tune(jm.scenarios.wing_rock(mu=85.0), ("gamma", "mu"), t_final=1.0, n=4, steps=2,
                   validation=0, progress=False, mode="forward",
                   samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)})
print(repr(r.history["cost"].tolist()))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, env=dict(__import__("os").environ, JAXMRAC_NO_CACHE="1"))  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    two = eval(out.stdout.strip().splitlines()[-1])
    one = jm.tuning.tune(jm.scenarios.wing_rock(mu=85.0), ("gamma", "mu"), t_final=1.0, n=4,
                         steps=2, validation=0, progress=False, mode="forward",
                         samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)})  # fmt: skip
    np.testing.assert_allclose(two, one.history["cost"], rtol=1e-8)


def test_a_float32_system_tunes_in_forward_mode_under_x64():
    # the forward-mode gradient of a float32 system came back float64 under x64, and optax's
    # finite-step guard (a cond) refused the mix of float64 updates and float32 variables
    s = jm.sim.astype(jm.scenarios.wing_rock(mu=85.0), jnp.float32)
    res = jm.tuning.tune(s, ("gamma",), t_final=0.1, n=4, steps=2, mode="forward", progress=False)
    assert np.isfinite(float(res.parameters["gamma"]))
    assert float(res.parameters["gamma"]) != 1000.0  # (the steps were applied)
    assert res.system.adaptive.channels[0].gamma.dtype == jnp.float32  # (still a float32 loop)
    # the same steps as the float64 system's, to float32's accuracy (1.7e-4 measured on a
    # cost of 1.8e-9)
    r64 = jm.tuning.tune(jm.scenarios.wing_rock(mu=85.0), ("gamma",), t_final=0.1, n=4, steps=2,
                         mode="forward", progress=False)  # fmt: skip
    np.testing.assert_allclose(res.history["cost"], r64.history["cost"], rtol=1e-3)
    assert float(res.parameters["gamma"]) == pytest.approx(float(r64.parameters["gamma"]),
                                                           rel=1e-5)  # fmt: skip


def test_an_evaluation_of_a_loop_with_nothing_varying_runs_n_alike():
    # no samples, no noise, nothing evaluated but the system itself: n identical runs (the
    # batch gets its n runs from the keys, which a noise-free loop does not read)
    s = jm.scenarios.wing_rock(mu=85.0)
    with pytest.warns(RuntimeWarning, match="the held-out runs are the training runs"):
        ev = jm.tuning.Evaluator(s, (), t_final=0.5, n=2)
    rep = ev(s)
    assert rep["ise"].shape == (2,) and rep["ise"][0] == rep["ise"][1]
    assert rep["ise"][0] == pytest.approx(float(jm.simulate(s, 0.5, save=False).metrics.ise))
