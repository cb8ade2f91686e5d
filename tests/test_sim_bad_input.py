"""Bad input: a clear `ValueError` naming the argument before anything is traced, and, inside
a transform, non-finite inputs stopped at t = 0 without reaching the other runs' values or
gradients (`Status.non_finite_input`)."""

import math
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmrac as jm
from jaxmrac.sim import Status

T = 1.0  # 200 samples
GAMMAS = [500.0, 800.0, 1000.0, 1200.0, 1500.0]


@pytest.fixture(scope="module")
def stable():
    return jm.scenarios.wing_rock(mu=85.0)


def _make(base):
    def make(p):
        return base.replace(gamma=p["gamma"], x0=p["x0"], Kx=p["Kx"])

    return make


def _params(base, gammas, Kx, bad=None):
    """Per-run γ and x0, and the shared gain Kx broadcast to every run; `bad` puts a NaN into
    run 3's γ or x0 (a run inserted between the others)."""
    g = list(gammas)
    x0 = [np.asarray(base.x0)] * len(g)
    if bad is not None:
        g.insert(3, np.nan if bad == "gamma" else 900.0)
        x0.insert(3, np.asarray(base.x0).copy())
        if bad == "x0":
            x0[3][1] = np.nan
    n = len(g)
    return dict(
        gamma=jnp.asarray(g), x0=jnp.asarray(np.stack(x0)), Kx=jnp.broadcast_to(Kx, (n, *Kx.shape))
    )


def _cost(how, make, base, bad):
    """(Σ ISE, metrics) of the batch as a function of the shared Kx, by `how`."""

    def cost(Kx):
        p = _params(base, GAMMAS, Kx, bad)
        if how == "vmap of simulate":
            res = jax.vmap(lambda q: jm.simulate(make(q), T, save=False))(p)
        else:
            res = jm.simulate_batch(make, T, params=p, layout=how)
        return res.metrics.ise.sum(), res.metrics

    return cost


@pytest.mark.parametrize(
    "how, bad", [("vmap of simulate", "gamma"), ("trailing", "x0"), ("vmap", "gamma")]
)
def test_a_nan_run_does_not_reach_the_others_values_or_gradient(stable, how, bad):
    """The issue's case: one run of six with a NaN γ or x0. Its ISE is that of t = 0 (zero),
    its status `non_finite_input`, and the gradient of the batch's total ISE with respect to
    a leaf all runs share equals that of the five good runs alone (it was NaN before)."""
    make = _make(stable)
    Kx = stable.nominal.Kx
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # (the batch warns; tested below)
        (c_bad, m_bad), g_bad = jax.value_and_grad(_cost(how, make, stable, bad), has_aux=True)(Kx)
    (c_good, m_good), g_good = jax.value_and_grad(_cost(how, make, stable, None), has_aux=True)(Kx)
    assert np.all(np.isfinite(np.asarray(g_bad)))
    np.testing.assert_allclose(np.asarray(g_bad), np.asarray(g_good), rtol=1e-12, atol=0)
    np.testing.assert_allclose(float(c_bad), float(c_good), rtol=1e-12)
    want = [Status.ok] * 3 + [Status.non_finite_input] + [Status.ok] * 2
    assert list(np.asarray(m_bad.status)) == want
    assert float(m_bad.t_diverged[3]) == 0.0 and float(m_bad.ise[3]) == 0.0
    keep = [0, 1, 2, 4, 5]
    np.testing.assert_allclose(np.asarray(m_bad.ise)[keep], np.asarray(m_good.ise), rtol=1e-12)


def test_concrete_non_finite_input_is_an_error_naming_the_leaf(stable):
    nan_x0 = eqx.tree_at(lambda s: s.x0, stable, stable.x0.at[2].set(jnp.nan))
    with pytest.raises(ValueError, match=r"system\.x0 must be finite"):
        jm.simulate(nan_x0, T)
    inf_gamma = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, stable, jnp.asarray(np.inf))
    with pytest.raises(ValueError, match=r"system\.adaptive\.channels\[0\]\.gamma must be"):
        jm.simulate(inf_gamma, T)
    # an infinity where it means something is an input like any other: mu = inf drops the
    # μ-term, error_bound = inf the check
    ok = jm.simulate(stable.replace(mu=np.inf, error_bound=np.inf), T, save=False)
    assert int(ok.status) == Status.ok


def test_a_batch_warns_about_its_non_finite_runs(stable):
    make = _make(stable)
    p = _params(stable, GAMMAS[:2], stable.nominal.Kx)
    p["gamma"] = p["gamma"].at[1].set(np.nan)
    with pytest.warns(RuntimeWarning, match="1 of 2 runs have non-finite inputs"):
        m = jm.simulate_batch(make, T, params=p).metrics
    assert list(np.asarray(m.status)) == [Status.ok, Status.non_finite_input]


def test_infinite_leaves_are_the_ones_declared(stable):
    names = {n for n, p in stable.parameter_specs().items() if not p.finite}
    assert names == {"mu", "divergence_bound", "error_bound"}
    assert len(stable.infinite_leaves()) == 3


@pytest.mark.parametrize("scenario", [jm.scenarios.wing_rock, jm.scenarios.spacecraft])
@pytest.mark.parametrize("dt", [0.0, -0.005, math.nan, math.inf])
def test_scenario_dt_is_checked_first(scenario, dt):
    with pytest.raises(ValueError, match=r"dt must be a finite number > 0 \(the controller"):
        scenario(dt=dt)


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("divergence_bound", 0.0, "divergence_bound must be a number > 0"),
        ("divergence_bound", -1.0, "divergence_bound must be a number > 0"),
        ("divergence_bound", math.nan, "divergence_bound must be a number > 0"),
        ("error_bound", -1.0, "error_bound must be a number > 0"),
        ("error_bound", 0.0, "error_bound must be a number > 0"),
        ("error_bound", math.nan, "error_bound must be a number > 0"),
    ],
)
def test_closed_loop_bounds_are_checked(stable, name, value, message):
    s = stable
    args = (s.plant, s.nominal, s.observer, s.reference, s.Cr, s.x0, s.xhat0, s.dt)
    with pytest.raises(ValueError, match=message):
        jm.ClosedLoop(*args, adaptive=s.adaptive, **{name: value})
    with pytest.raises(ValueError, match=message):
        s.replace(**{name: value})
    jm.ClosedLoop(*args, adaptive=s.adaptive, **{name: math.inf})  # inf: no check


def test_keys_are_checked(stable):
    n = 2
    cases = {
        "float": jnp.ones((n, 2)),
        "wrong raw shape": jnp.ones((n, 3), jnp.uint32),
        "typed, extra axis": jax.random.split(jax.random.key(0), (n, 2)),
    }
    for keys in cases.values():
        with pytest.raises(ValueError, match="keys must be a typed jax.random key array"):
            jm.simulate_batch(stable, T, keys=keys)
    with pytest.raises(ValueError, match="keys must hold one key per run"):
        jm.simulate_batch(stable, T, keys="abc")
    with pytest.raises(ValueError, match="key must be a typed jax.random key array of shape"):
        jm.simulate(stable, T, key=jnp.ones(3))
    with pytest.raises(ValueError, match="key must be a typed jax.random key array of shape"):
        jm.simulate(stable, T, key=jax.random.split(jax.random.key(0), 2))
    # raw uint32 key data of the default implementation is accepted
    raw = jax.random.key_data(jax.random.split(jax.random.key(0), n))
    assert jm.simulate_batch(stable, T, keys=raw).metrics.ise.shape == (n,)


def test_empty_batches_and_devices_are_errors(stable):
    with pytest.raises(ValueError, match="the batch is empty"):
        jm.simulate_batch(stable, T, keys=jax.random.split(jax.random.key(0), 0))
    with pytest.raises(ValueError, match="the batch is empty"):
        empty = dict(gamma=jnp.zeros(0), x0=jnp.zeros((0, 4)), Kx=jnp.zeros((0, 1, 2)))
        jm.simulate_batch(_make(stable), T, params=empty)
    with pytest.raises(ValueError, match="devices must hold at least one device"):
        jm.simulate_batch(stable, T, keys=jax.random.split(jax.random.key(0), 2), devices=[])
    with pytest.raises(ValueError, match="devices must hold at least one device"):
        jm.compile_batch(_make(stable), T, chunk_size=2, devices=[])
    with pytest.raises(ValueError, match="devices must be a list of jax devices"):
        jm.compile_batch(_make(stable), T, chunk_size=2, devices="cpu")  # (not a platform)
    with pytest.raises(ValueError, match=r"got 0 in it"):
        jm.compile_batch(_make(stable), T, chunk_size=2, devices=[0])


def test_numpy_integers_are_ints(stable):
    """Wherever an int is asked for, a NumPy integer is one too."""
    a = jm.simulate(stable, T, save_every=np.int64(10))
    b = jm.simulate(stable, T, save_every=10)
    np.testing.assert_array_equal(np.asarray(a.y), np.asarray(b.y))
    s = jm.scenarios.spacecraft(2, n_y_taps=np.int64(11), n_u_taps=np.int32(3))
    assert s.adaptive.delay_line.n_y_taps == 11 and type(s.adaptive.delay_line.n_y_taps) is int
    with pytest.raises(ValueError, match="n_substeps must be a positive int"):
        jm.scenarios.wing_rock(n_substeps=1.5)
    assert jm.scenarios.wing_rock(n_substeps=np.int64(2)).n_substeps == 2
    assert jm.sim.metrics.HighPassRMS("u", 1.0, order=np.int64(2)).order == 2
    with pytest.raises(ValueError, match="save_every must be a positive int"):
        jm.simulate(stable, T, save_every=2.0)
    with pytest.raises(ValueError, match="chunk_size must be a positive int"):
        jm.compile_batch(_make(stable), T, chunk_size=np.float64(4))


def test_a_component_swapped_after_construction_is_checked_by_simulate(stable):
    # eqx.tree_at skips the constructor's shape check: a two-command Step on a one-output
    # loop ran, the nominal controller reading the sum of both commands
    bad = eqx.tree_at(lambda s: s.reference, stable, jm.sim.Step(jnp.array([1.0, 2.0])))
    with pytest.raises(ValueError, match=r"reference must return shape \(1,\)"):
        jm.simulate(bad, 0.1)


def test_out_of_range_values_of_a_batch_are_errors_naming_the_run(stable):
    """`make` runs under vmap, where `replace` cannot see the values: the runner checks each
    concrete run's named parameters against their ranges (NaN is left to the screen)."""
    make = lambda g: stable.replace(gamma=g)
    with pytest.raises(
        ValueError, match=r"run 1 of the batch \(and 1 more: 3\): gamma_W1/gamma must"
    ):
        jm.simulate_batch(make, T, params=jnp.array([1.0, -1.0, 2.0, -3.0]))
    tree_at = lambda g: eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, stable, g)
    with pytest.raises(ValueError, match=r"run 1 of the batch: gamma_W1/gamma must be a finite"):
        jm.simulate_batch(tree_at, T, params=jnp.array([1.0, -1.0]))  # (a make without replace)
    keys = jax.random.split(jax.random.key(0), 2)
    with pytest.raises(ValueError, match=r"gamma_W1/gamma must be a finite number >= 0"):
        jm.simulate_batch(tree_at(jnp.asarray(-1.0)), T, keys)  # (one system for every key)
    # not refused: params closed over inside a user's jit (traced: left to the screen), and
    # a keys-only batch whose params hold nothing
    ok = jax.jit(lambda k: jm.simulate_batch(make, T, k, params=jnp.array([800.0, 900.0])))(keys)
    assert ok.status.tolist() == [Status.ok, Status.ok]
    assert jm.simulate_batch(lambda p: stable, T, keys, params={}).status.tolist() == [0, 0]
    runner = jm.compile_batch(lambda lam: stable.replace(Lambda=lam), T, chunk_size=2)
    with pytest.raises(
        ValueError, match=r"run 1 of the batch: d0/Lambda must be a finite number > 0"
    ):
        runner(jnp.array([1.0, 0.0]))
    batched = jax.vmap(make)(jnp.array([1.0, -2.0]))  # (the batched ClosedLoop form)
    with pytest.raises(ValueError, match=r"run 1 of the batch: gamma_W1/gamma must be"):
        jm.simulate_batch(batched, T)
    with pytest.warns(RuntimeWarning, match="1 of 2 runs have non-finite inputs"):
        res = jm.simulate_batch(make, T, params=jnp.array([1.0, jnp.nan]))
    assert res.status.tolist() == [Status.ok, Status.non_finite_input]
    # under grad the values are traced: no check, and the gradient is that of the runs
    g = jax.grad(lambda x: jm.simulate_batch(make, T, params=x).metrics.ise.sum())(
        jnp.array([800.0, 1000.0])
    )
    assert np.all(np.isfinite(g))


def test_simulate_checks_the_range_of_a_leaf_set_by_tree_at(stable):
    bad = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, stable, jnp.asarray(-1.0))
    with pytest.raises(ValueError, match=r"gamma_W1/gamma must be a finite number >= 0.*got -1.0"):
        jm.simulate(bad, T, save=False)
    off = eqx.tree_at(lambda s: s.adaptive.mu, stable, jnp.asarray(jnp.inf))  # (inf allowed)
    assert jm.simulate(off, T, save=False).status == Status.ok


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (
            {"t_final": "1.0"},
            r"t_final must be a real number \(the horizon in seconds\), got '1.0'",
        ),
        ({"t_final": True}, "t_final must be a real number"),
        ({"checkpoint": "no"}, "checkpoint must be True or False, got 'no'"),
    ],
)
def test_loose_types_are_errors(stable, kwargs, match):
    args = {"t_final": T, "save": False, **kwargs}
    t_final = args.pop("t_final")
    with pytest.raises(ValueError, match=match):
        jm.simulate(stable, t_final, **args)
    with pytest.raises(ValueError, match=match):  # (compile_batch: when it is made)
        jm.compile_batch(lambda g: stable.replace(gamma=g), t_final, chunk_size=2, **args)


def test_loose_types_elsewhere_are_errors(stable):
    with pytest.raises(ValueError, match=r"t_final must be a finite number > 0.*got -1.0"):
        jm.compile_batch(lambda g: stable.replace(gamma=g), -1.0, chunk_size=2)
    with pytest.raises(ValueError, match="SaveAt signals must be a name or a sequence"):
        jm.sim.SaveAt(signals=None)
    with pytest.raises(ValueError, match="gamma must be a number or an array of numbers"):
        stable.replace(gamma=np.bool_(True))
    with pytest.raises(ValueError, match="gamma must be a number or an array of numbers"):
        stable.replace(gamma=None)
    # accepted: a list holding tracers (a make building x0 from a sample), JAX's extra floats
    x0 = jax.jit(lambda a: stable.replace(x0=[a, 0.0, 0.0, 0.0]).x0)(0.1)
    np.testing.assert_allclose(np.asarray(x0), [0.1, 0.0, 0.0, 0.0])
    assert (
        float(stable.replace(gamma=jnp.asarray(900.0, jnp.bfloat16)).parameters()["gamma"]) == 900
    )


@pytest.mark.parametrize(
    "solver,match",
    [
        ("ImplicitEuler", "tolerances for the implicit solver have not been specified"),
        ("EulerHeun", r"its terms are not one ODE's \(it solves SDEs"),
        ("SemiImplicitEuler", "its terms are not one ODE's"),
    ],
)
def test_diffrax_solvers_that_cannot_step_an_ode_are_refused_when_built(solver, match):
    import diffrax

    with pytest.raises(
        ValueError, match=rf"integrator={solver}\(\) cannot take fixed steps.*{match}"
    ):
        jm.scenarios.wing_rock(integrator=getattr(diffrax, solver)())


def test_an_implicit_diffrax_solver_with_tolerances_runs():
    import diffrax

    exact = jm.scenarios.wing_rock(mu=85.0, n_substeps=2)
    finder = diffrax.VeryChord(rtol=1e-10, atol=1e-10)
    implicit = jm.scenarios.wing_rock(
        mu=85.0, n_substeps=2, integrator=diffrax.Kvaerno3(root_finder=finder)
    )
    a, b = jm.simulate(exact, 0.5), jm.simulate(implicit, 0.5)
    assert b.status == Status.ok
    # 3rd order against RK4 over 100 samples of 2.5 ms: agree to the integrators' error
    np.testing.assert_allclose(np.asarray(b.y), np.asarray(a.y), atol=1e-6)


def test_a_float32_horizon_is_a_whole_number_of_samples(stable):
    # np.float32(0.1) is 0.10000000149: whole to float32's precision, refused at 1e-9
    a = jm.simulate(stable, np.float32(0.1), save=False)
    b = jm.simulate(stable, 0.1, save=False)
    assert float(a.ise) == float(b.ise)
    with pytest.raises(ValueError, match="is not a whole number of samples"):
        jm.simulate(stable, np.float32(0.1013), save=False)


def test_implicit_diffrax_solvers_are_refused_in_batches_with_the_way_out():
    import diffrax

    finder = diffrax.VeryChord(rtol=1e-8, atol=1e-8)
    s = jm.scenarios.wing_rock(mu=85.0, integrator=diffrax.Kvaerno3(root_finder=finder))
    with pytest.raises(ValueError, match=r"Kvaerno3\(\) is an implicit diffrax solver.*jax.vmap"):
        jm.simulate_batch(lambda g: s.replace(gamma=g), 0.05, params=jnp.array([500.0, 1e3]))
    with pytest.raises(ValueError, match="is an implicit diffrax solver"):
        jm.simulate_batch(s, 0.05, jax.random.split(jax.random.key(0), 2))


def test_raw_keys_are_typed_keys_same_numbers_one_program():
    # raw uint32 key data is wrapped as typed keys: the same noise, and no second program
    s = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    typed = jax.random.split(jax.random.key(4), 3)
    a = jm.simulate_batch(s, T, keys=typed).metrics.ise
    compiled = []

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(kw.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        b = jm.simulate_batch(s, T, keys=jax.random.key_data(typed)).metrics.ise
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert [f for f in compiled if "random_wrap" not in str(f)] == []
    one = jm.simulate(s, T, key=typed[1], save=False).metrics.ise
    raw = jm.simulate(s, T, key=jax.random.key_data(typed[1]), save=False).metrics.ise
    assert float(one) == float(raw) == pytest.approx(float(b[1]), rel=1e-12)  # (layouts)


def test_float32_times_read_as_the_decimal_written():
    # np.float32(0.005) is 0.004999999888..., which divides no 0.15 s delay or 1 s horizon:
    # a float32 period, horizon or window start is read as the decimal it was written as
    s = jm.scenarios.wing_rock(mu=85.0, dt=np.float32(0.005), delay=np.float32(0.15))
    assert s.dt == 0.005 and s == jm.scenarios.wing_rock(mu=85.0)
    sc = jm.scenarios.spacecraft(dt=jnp.float32(0.001))
    assert sc.dt == 0.001
    ise = jm.sim.metrics.ISE(t0=np.float32(0.05))
    assert ise.t0 == 0.05
    a = jm.simulate(s, np.float32(T), save=False, metrics={"w": ise})
    b = jm.simulate(s, T, save=False, metrics={"w": jm.sim.metrics.ISE(t0=0.05)})
    assert float(a.metrics["w"]) == float(b.metrics["w"])


def test_gamma_zero_is_no_adaptation_in_both_scenarios():
    # gamma >= 0 as the law documents (0 switches a block off), for the wing rock as for the
    # spacecraft: the loop is then the nominal one, exactly
    off = jm.simulate(jm.scenarios.wing_rock(gamma=0.0), T, save=False).metrics
    nominal = jm.simulate(jm.scenarios.wing_rock(adaptive=False), T, save=False).metrics
    assert float(off.ise) == float(nominal.ise) > 0
    with pytest.raises(ValueError, match="gamma must be a finite number >= 0"):
        jm.scenarios.wing_rock(gamma=-1.0)


def test_replace_checks_what_a_range_cannot():
    # J's range is "real" entry by entry; replace checks the plant as its constructor does
    sc = jm.scenarios.spacecraft()
    J = np.asarray(sc.plant.J)
    with pytest.raises(ValueError, match=r"replace\(J=...\): J must be symmetric positive"):
        sc.replace(J=-J)
    with pytest.raises(ValueError, match=r"replace\(delta=...\): the mass matrix"):
        sc.replace(delta=100.0 * np.asarray(sc.plant.delta))
    assert np.array_equal(np.asarray(sc.replace(J=2.0 * J).plant.J), 2.0 * J)
    # a tracer is not checked (the simulation flags what goes wrong)
    jax.jit(lambda j: sc.replace(J=j).plant.J)(-J)
    uav = jm.scenarios.flexible_uav()
    with pytest.raises(ValueError, match="must have no unstable eigenvalues"):
        uav.replace(A=-np.asarray(uav.plant.A))


def test_a_batch_treats_its_first_run_as_the_others(stable):
    # the batch's layout probe is built from run 0's concrete values: it must not check them
    # (replace would refuse a NaN there that the screen stops in any other run, and name no run)
    class SetGamma:
        def __call__(self, g):
            return stable.replace(gamma=g)

    make = SetGamma()
    with pytest.warns(RuntimeWarning, match="non-finite inputs"):
        first = jm.simulate_batch(make, T, params=jnp.asarray([np.nan, 1000.0])).metrics
    with pytest.warns(RuntimeWarning, match="non-finite inputs"):
        second = jm.simulate_batch(make, T, params=jnp.asarray([1000.0, np.nan])).metrics
    assert np.asarray(first.status).tolist() == [int(Status.non_finite_input), 0]
    assert np.asarray(second.status).tolist() == [0, int(Status.non_finite_input)]
    assert float(first.ise[1]) == float(second.ise[0])
    for bad in ([-1.0, 1000.0], [1000.0, -1.0]):
        run = int(np.argmin(bad))
        with pytest.raises(ValueError, match=rf"run {run} of the batch: gamma_W1/gamma must be"):
            jm.simulate_batch(make, T, params=jnp.asarray(bad))
