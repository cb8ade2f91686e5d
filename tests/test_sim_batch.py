"""`jaxmrac.sim.simulate_batch` and `jaxmrac.compile_batch`: chunked, sharded batches equal
`vmap` of `simulate`, in both layouts."""

import os
import subprocess
import sys
import textwrap
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import MatmulError

import jaxmrac as jm
from jaxmrac._params import Parameter

T = 1.0  # 200 samples


@pytest.fixture(scope="module")
def stable():
    return jm.scenarios.wing_rock(mu=85.0)


def _make(system):
    def make(p):
        s = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, system, p["gamma"])
        return eqx.tree_at(lambda s: s.plant.b, s, p["b"])

    return make


def _params(system, n):
    return dict(
        gamma=jnp.linspace(500.0, 1500.0, n),
        b=system.plant.b[None, :] * jnp.linspace(0.8, 1.2, n)[:, None],
    )


def _assert_same(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(la, lb):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_function_form_equals_vmap_with_padding(stable):
    # 5 runs in chunks of 2: three chunks, the last padded with a repeat of run 5
    make, p = _make(stable), _params(stable, 5)
    got = jm.sim.simulate_batch(make, T, params=p, chunk_size=2, save=True)
    want = jax.vmap(lambda q: jm.simulate(make(q), T))(p)
    assert got.y.shape == (5, 200, 1)
    _assert_same(got, want)


def test_batched_system_form_equals_function_form(stable):
    make, p = _make(stable), _params(stable, 3)
    got = jm.sim.simulate_batch(eqx.filter_vmap(make)(p), T)
    want = jm.sim.simulate_batch(make, T, params=p)
    _assert_same(got.metrics, want.metrics)
    assert got.y is None  # save=False by default for batches


def test_keys_form_runs_one_noisy_run_per_key():
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    keys = jax.random.split(jax.random.key(3), 4)
    got = jm.sim.simulate_batch(noisy, T, keys, save=True, save_every=10)
    want = jax.vmap(lambda k: jm.simulate(noisy, T, k, save_every=10))(keys)
    _assert_same(got, want)
    assert float(jnp.max(jnp.abs(got.y[0] - got.y[1]))) > 1e-4  # the keys are used


def test_diverging_run_stays_in_its_row(stable):
    # b5 ×40 with Δ ×8 drives run 1 unstable (as in test_simulate); the others are unaffected
    make = _make(stable)
    p = _params(stable, 3)
    p["b"] = p["b"].at[1, 5].multiply(40.0)

    def make_div(q):
        s = make(q)
        return eqx.tree_at(lambda s: s.plant.delta_gain, s, 1.0 + 7.0 * (q["b"][5] > 1.0))

    got = jm.sim.simulate_batch(make_div, 10.0, params=p, chunk_size=2)
    assert list(np.asarray(got.diverged)) == [False, True, False]
    single = jm.simulate(make_div(jax.tree_util.tree_map(lambda x: x[2], p)), 10.0, save=False)
    np.testing.assert_allclose(got.ise[2], single.ise, rtol=1e-12)


def test_gradient_through_batch_equals_gradient_through_vmap(stable):
    make = _make(stable)
    p = _params(stable, 3)

    def cost_batch(g):
        q = dict(p, gamma=g)
        return jnp.sum(jm.sim.simulate_batch(make, 0.25, params=q, chunk_size=2).ise)

    def cost_vmap(g):
        q = dict(p, gamma=g)
        return jnp.sum(jax.vmap(lambda r: jm.simulate(make(r), 0.25, save=False).ise)(q))

    g_b, g_v = jax.grad(cost_batch)(p["gamma"]), jax.grad(cost_vmap)(p["gamma"])
    assert np.all(np.isfinite(g_b)) and float(jnp.max(jnp.abs(g_b))) > 0
    np.testing.assert_allclose(g_b, g_v, rtol=1e-10)


def test_bad_input(stable):
    make, p = _make(stable), _params(stable, 3)
    with pytest.raises(ValueError, match="pass params="):
        jm.sim.simulate_batch(make, T)
    with pytest.raises(ValueError, match="share one leading batch size"):
        jm.sim.simulate_batch(make, T, params=dict(p, gamma=p["gamma"][:2]))
    with pytest.raises(ValueError, match="needs keys="):
        jm.sim.simulate_batch(stable, T)
    with pytest.raises(ValueError, match="params is for the function form"):
        jm.sim.simulate_batch(stable, T, params=p)
    with pytest.raises(ValueError, match="pass keys="):
        noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
        jm.sim.simulate_batch(_make(noisy), T, params=p)
    with pytest.raises(
        ValueError, match=r"save_every \(or SaveAt\(every=...\)\) must be a positive int dividing"
    ):
        jm.sim.simulate_batch(make, T, params=p, save_every=7)
    with pytest.raises(ValueError, match="must return a ClosedLoop"):
        jm.sim.simulate_batch(lambda q: q, T, params=p)


def test_sharded_over_two_host_devices_equals_vmap():
    # a fresh process: configure_cpu must run before JAX starts its backend
    code = textwrap.dedent(
        """
        import jaxmrac as jm
        jm.configure_cpu(n_devices=2)
        import equinox as eqx, jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)
        assert len(jax.devices()) == 2
        s = jm.scenarios.wing_rock(mu=85.0)
        make = lambda g: eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, s, g)
        g = jnp.linspace(500.0, 1500.0, 5)
        got = jm.sim.simulate_batch(make, 0.5, params=g, chunk_size=2, save=True)
        want = jax.vmap(lambda x: jm.simulate(make(x), 0.5))(g)
        np.testing.assert_allclose(got.y, want.y, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got.ise, want.ise, rtol=1e-12)
        # results and gradients come back on one device, not sharded over the two
        one = jax.sharding.SingleDeviceSharding
        assert isinstance(got.ise.sharding, one), got.ise.sharding
        cost = lambda x: jnp.sum(jm.sim.simulate_batch(make, 0.5, params=x, chunk_size=2).ise)
        gr = jax.grad(cost)(g)
        assert isinstance(gr.sharding, one), gr.sharding
        print("OK")
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("OK")


# --- the batch-trailing layout (the default where supported) against vmap of `simulate`


def _spacecraft_ch4():
    # every piece of the law at once: three channels (delay line, u_x, diagonal u_r), the zoh
    # rule, the filtered error, per-channel mu divisors, sensor noise
    return jm.scenarios.spacecraft(4, noise=True, filtered=True, gamma_W2=5.0, gamma_d=10.0)


def test_trailing_layout_equals_vmap_on_the_spacecraft():
    sc = _spacecraft_ch4()
    lams = jnp.asarray(np.random.default_rng(0).uniform(0.6, 1.4, size=(5, 3)))
    keys = jax.random.split(jax.random.key(1), 5)

    def make(lam):
        return eqx.tree_at(lambda m: m.plant.Lambda, sc, lam)

    kw = dict(params=lams, chunk_size=2, save=True, save_every=5)
    got = jm.sim.simulate_batch(make, 0.5, keys, layout="trailing", **kw)
    want = jm.sim.simulate_batch(make, 0.5, keys, layout="vmap", **kw)
    loop = jm.simulate(make(lams[3]), 0.5, keys[3], save_every=5)
    assert (
        got.y.shape == (5, 20, 3)
        and got.W[0].shape == (5, 20) + sc.adaptive.init_weights()[0].shape
    )
    la, lb = jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    for x, y in zip(la, lb):
        assert x.shape == y.shape and x.dtype == y.dtype
        # sums in another order: equal up to rounding
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(got.u[3], loop.u, rtol=1e-9, atol=1e-11)
    assert float(jnp.max(jnp.abs(got.final_W[0]))) > 0  # the weights moved


def test_trailing_layout_with_a_piecewise_reference_and_shared_leaves(stable):
    ref = jm.sim.PiecewiseConstant([0.0, 0.3, 0.6], [[0.5], [1.0], [-0.2]])
    s = eqx.tree_at(lambda s: s.reference, stable, ref)
    # only the plant's b varies: everything else is shared (trailing axis of length 1)
    make = lambda b: eqx.tree_at(lambda s: s.plant.b, s, b)
    b = stable.plant.b[None, :] * jnp.linspace(0.9, 1.1, 3)[:, None]
    got = jm.sim.simulate_batch(make, 1.0, params=b, save=True, layout="trailing")
    want = jax.vmap(lambda q: jm.simulate(make(q), 1.0))(b)
    np.testing.assert_allclose(got.y, want.y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.r[:, :, 0], want.r[:, :, 0], rtol=0, atol=0)
    assert set(np.unique(np.asarray(got.r))) == {0.5, 1.0, -0.2}


def test_trailing_layout_gradient_equals_vmap_gradient(stable):
    make, p = _make(stable), _params(stable, 3)

    def cost(g, layout):
        q = dict(p, gamma=g)
        res = jm.sim.simulate_batch(make, 0.25, params=q, layout=layout, checkpoint=True,
                                    save_every=5)  # fmt: skip
        return jnp.sum(res.ise)

    g_t = jax.grad(cost)(p["gamma"], "trailing")
    g_v = jax.grad(cost)(p["gamma"], "vmap")
    assert np.all(np.isfinite(g_t)) and float(jnp.max(jnp.abs(g_t))) > 0
    np.testing.assert_allclose(g_t, g_v, rtol=1e-10)


def test_layout_choice_and_errors(stable):
    make, p = _make(stable), _params(stable, 2)
    with pytest.raises(ValueError, match="layout must be one of"):
        jm.sim.simulate_batch(make, T, params=p, layout="columns")
    odd = eqx.tree_at(lambda s: s.reference, stable, _Ramp())
    with pytest.raises(ValueError, match="layout='trailing' is not available: the reference"):
        jm.sim.simulate_batch(lambda q: odd, T, params=p, layout="trailing")
    # auto falls back to vmap for such a system and still runs it
    got = jm.sim.simulate_batch(lambda q: odd, T, params=p)
    want = jm.simulate(odd, T, save=False)
    np.testing.assert_allclose(got.ise[0], want.ise, rtol=1e-12)


class _Ramp(eqx.Module):
    def __call__(self, t):
        return jnp.reshape(0.5 * t, (1,))


def test_a_plant_that_indexes_its_last_axis_cannot_claim_batch_trailing(stable):
    from typing import ClassVar

    class LastAxis(jm.plants.WingRock):
        batch_trailing: ClassVar[bool] = True

        def output(self, state):  # indexes the last axis: wrong for a batch-trailing array
            return state[..., :1]

    s = eqx.tree_at(lambda s: s.plant, stable, LastAxis())
    make = lambda g: eqx.tree_at(lambda x: x.adaptive.channels[0].gamma, s, g)
    g = jnp.array([900.0, 1100.0])
    with pytest.raises(ValueError, match="LastAxis.output does not treat trailing axes"):
        jm.sim.simulate_batch(make, T, params=g)
    got = jm.sim.simulate_batch(make, T, params=g, layout="vmap")  # the way out it names
    want = jax.vmap(lambda x: jm.simulate(make(x), T, save=False))(g)
    np.testing.assert_allclose(got.ise, want.ise, rtol=1e-12)

    class SumsItsCoefficients(jm.plants.WingRock):
        batch_trailing: ClassVar[bool] = True

        def vector_field(self, t, state, u):  # a full reduction over a (sampled) leaf: right
            return super().vector_field(t, state, u) * jnp.sum(self.b) / 0.4769  # for one run,
            # wrong for a chunk whose runs have their own b (shape (6, N): it sums them all)

    s = eqx.tree_at(lambda s: s.plant, stable, SumsItsCoefficients())
    make = lambda b: s.replace(b=b)  # noqa: E731
    b = jnp.stack([s.plant.b, 1.1 * s.plant.b])
    with pytest.raises(ValueError, match="SumsItsCoefficients.vector_field does not treat"):
        jm.sim.simulate_batch(make, T, params=b)


def test_jaxmrac_plants_treat_trailing_axes_as_a_batch():
    """The batch runner skips its trailing check for jaxmrac's own plants (start-up time):
    this is where they pass it, each with its scenario's leaves, two runs against one."""
    from jaxmrac.sim import _layout

    systems = [
        jm.scenarios.wing_rock(),
        *(jm.scenarios.spacecraft(ch, noise=ch == 3) for ch in (2, 3, 4)),
        jm.scenarios.flexible_uav(adaptive=False),
        jm.scenarios.flexible_uav(chapter=4),
    ]
    assert {type(s.plant) for s in systems} == set(_layout.TESTED_PLANTS)
    for s in systems:
        _layout._CHECKED.discard(_layout._structure(s.plant))
        _layout.check_trailing_plant(s.plant, s.x0, tested_too=True)  # (raises if not)
        assert _layout._structure(s.plant) in _layout._CHECKED


# --- compile_batch: a runner of one chunk at a time, compiled once


class _CompileCounter:
    """Counts XLA backend compilations of functions whose name contains `name`."""

    def __init__(self, name):
        self.name, self.n = name, 0

    def __call__(self, event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration" and self.name in str(
            kw.get("fun_name", "")
        ):
            self.n += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self)


def test_compile_batch_equals_simulate_batch_and_compiles_once(stable):
    make, p = _make(stable), _params(stable, 7)
    runner = jm.compile_batch(make, T, chunk_size=3, device_chunk=2)
    with _CompileCounter("_run") as count:
        chunks = [runner(jax.tree_util.tree_map(lambda x, i=i: x[i : i + 3], p)) for i in (0, 3, 6)]
        assert count.n == 1  # the short last chunk (1 run) is padded, not recompiled
        again = runner(jax.tree_util.tree_map(lambda x: x[:2], p))
        assert count.n == 1
    assert [c.ise.shape[0] for c in chunks] == [3, 3, 1] and runner.padded_size == 4
    got = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *chunks)
    _assert_same(got, jm.sim.simulate_batch(make, T, params=p, chunk_size=2))
    np.testing.assert_array_equal(again.ise, chunks[0].ise[:2])
    # one device, whatever the mesh: a following jitted step sees one sharding
    assert isinstance(got.ise.sharding, jax.sharding.SingleDeviceSharding)
    assert runner.layout == "trailing" and runner.n_steps == 200


def test_compile_batch_with_keys_and_gradient():
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    make = lambda g: noisy.replace(gamma=g)
    runner = jm.compile_batch(make, 0.25, chunk_size=4)
    g = jnp.array([900.0, 1100.0, 1300.0])
    keys = jax.random.split(jax.random.key(5), 3)
    res = runner(g, keys)
    want = jax.vmap(lambda x, k: jm.simulate(make(x), 0.25, k, save=False))(g, keys)
    np.testing.assert_allclose(res.ise, want.ise, rtol=1e-12)
    cost = lambda gg: jnp.sum(runner(gg, keys).ise)
    grad = jax.grad(cost)(g)
    want_g = jax.grad(lambda gg: jnp.sum(jax.vmap(lambda x, k: jm.simulate(make(x), 0.25, k, save=False).ise)(gg, keys)))(g)  # fmt: skip
    np.testing.assert_allclose(grad, want_g, rtol=1e-10)
    assert isinstance(grad.sharding, jax.sharding.SingleDeviceSharding)
    with pytest.raises(ValueError, match="at most chunk_size=4 runs per call, got 5"):
        runner(jnp.ones(5) * 1000.0, jax.random.split(jax.random.key(0), 5))
    with pytest.raises(ValueError, match="pass keys="):
        runner(g)


def test_compile_batch_bad_input(stable):
    with pytest.raises(ValueError, match="make must be a function params -> ClosedLoop"):
        jm.compile_batch(stable, T, chunk_size=4)
    with pytest.raises(ValueError, match="chunk_size must be a positive int"):
        jm.compile_batch(_make(stable), T, chunk_size=0)
    with pytest.raises(ValueError, match="devices must hold at least one device"):
        jm.compile_batch(_make(stable), T, chunk_size=4, devices=[])
    with pytest.raises(ValueError, match="the batch is empty"):
        jm.compile_batch(_make(stable), T, chunk_size=4)(_params(stable, 0))


class _FirstOrder(jm.plants.AbstractPlant):
    """The plant of docs/architecture.md ("How to add a plant"): ṡ = -a s + u."""

    a: jax.Array
    n_state: ClassVar[int] = 1
    n_x: ClassVar[int] = 1
    n_y: ClassVar[int] = 1
    n_u: ClassVar[int] = 1
    batch_trailing: ClassVar[bool] = True

    def vector_field(self, t, s, u):
        return -self.a * s + u

    def output(self, s):
        return s[:1]

    regulated_output = output

    def modeled_state(self, s):
        return s

    def parameters(self):
        return {"a": Parameter(lambda p: p.a, "positive", "the pole")}


def test_a_user_plant_declaring_batch_trailing_runs_in_that_layout():
    a = jnp.asarray(1.0)
    plant = _FirstOrder(a)
    obs = jm.control.Observer(*(jnp.array([[v]]) for v in (-1.0, 1.0, 1.0, 4.0)))
    nominal = jm.control.NominalController(jnp.array([[2.0]]), jnp.array([[3.0]]))
    loop = jm.ClosedLoop(plant, nominal, obs, jm.sim.Step([1.0]), [[1.0]], [0.0], [0.0], 0.01)
    assert "a" in loop.parameters()
    make = lambda v: loop.replace(a=v)
    v = jnp.array([0.5, 1.0, 2.0])
    runner = jm.compile_batch(make, 2.0, chunk_size=3)
    got = runner(v)
    assert runner.layout == "trailing"
    want = jax.vmap(lambda x: jm.simulate(make(x), 2.0, save=False))(v)
    np.testing.assert_allclose(got.ise, want.ise, rtol=1e-12)
    # the steady state, independently: 0 = -a s + u, 0 = A x̂ + B u + L(s - x̂), u = 3 r - 2 x̂
    # (A = -1, B = 1, L = 4, r = 1, a = 2)
    s_ss, _ = np.linalg.solve([[-2.0, -2.0], [4.0, -1.0 - 4.0 - 2.0]], [-3.0, -3.0])
    res = jm.simulate(make(v[2]), 20.0)
    assert float(res.y[-1, 0]) == pytest.approx(s_ss, abs=1e-6)


class _SumU2(jm.sim.metrics.AbstractMetric):
    """∫ |u|² dt written with a full reduction, jnp.sum: right for one run, wrong for a chunk."""

    def init(self, signals, dt):
        return jnp.zeros((), signals.u.dtype)

    def update(self, state, signals, k, dt):
        return state + dt * jnp.sum(signals.u**2)


class _SumU2Declared(_SumU2):
    batch_trailing: ClassVar[bool] = True  # (wrongly)


def test_user_metrics_and_error_signals_never_mix_the_runs_of_a_chunk(stable):
    # a metric or an error signal that does not declare batch_trailing runs its batches in the
    # vmap layout (before: a jnp.sum metric read the sum over the chunk in every row); one that
    # declares it wrongly is an error
    gammas = jnp.array([200.0, 1000.0, 3000.0])
    make = lambda g: stable.replace(gamma=g)  # noqa: E731
    one = jax.vmap(lambda g: jm.simulate(make(g), 1.0, save=False,
                                         metrics={"u2": _SumU2()}).metrics["u2"])(gammas)  # fmt: skip
    assert len(set(np.asarray(one).round(6).tolist())) == 3
    got = jm.simulate_batch(make, 1.0, params=gammas, metrics={"u2": _SumU2()})
    np.testing.assert_allclose(got.metrics["u2"], one, rtol=1e-12)
    runner = jm.compile_batch(make, 1.0, chunk_size=3, metrics={"u2": _SumU2()})
    with pytest.raises(AttributeError, match="known after the runner's first call"):
        _ = runner.layout
    runner(gammas)
    assert runner.layout == "vmap"
    with pytest.raises(ValueError, match=r"metric 'u2' \(_SumU2Declared\) declares batch_trailing"):
        jm.simulate_batch(make, 1.0, params=gammas, metrics={"u2": _SumU2Declared()})

    class BrokenMetric(_SumU2Declared):  # its own error, in one run as in two: shown as it is
        def init(self, signals, dt):
            raise ValueError("the metric's own complaint")

    with pytest.raises(ValueError, match="the metric's own complaint"):
        jm.simulate_batch(make, 1.0, params=gammas, metrics={"u2": BrokenMetric()})
    err = MatmulError(stable.adaptive.error.M)
    with_err = eqx.tree_at(lambda s: s.adaptive.error, stable, err)
    make_e = lambda g: with_err.replace(gamma=g)  # noqa: E731
    want = jax.vmap(lambda g: jm.simulate(make_e(g), 1.0, save=False).metrics.ise)(gammas)
    got = jm.simulate_batch(make_e, 1.0, params=gammas)
    np.testing.assert_allclose(got.metrics.ise, want, rtol=1e-12)
    with pytest.raises(ValueError, match=r"error signal \(MatmulError\) does not declare"):
        jm.simulate_batch(make_e, 1.0, params=gammas, layout="trailing")

    class MatmulDeclared(MatmulError):  # `@` mixes a chunk's runs: caught by the check
        batch_trailing = True

    wrong = eqx.tree_at(lambda s: s.adaptive.error, stable, MatmulDeclared(err.M))
    with pytest.raises(ValueError, match="error signal MatmulDeclared declares batch_trailing"):
        jm.simulate_batch(lambda g: wrong.replace(gamma=g), 1.0, params=gammas)
    filtered = eqx.tree_at(lambda s: s.adaptive.error, stable,
                           jm.control.FilteredError(MatmulDeclared(err.M), 0.1))  # fmt: skip
    with pytest.raises(ValueError, match="error signal MatmulDeclared declares batch_trailing"):
        jm.simulate_batch(lambda g: filtered.replace(gamma=g), 1.0, params=gammas)

    class MatvecError(MatmulError):  # the same signal on leading axes: runs batch-trailing
        batch_trailing = True

        def step(self, d, state, inputs):
            e = self.scale * jm.ops.matvec(self.M, inputs.y - inputs.y_hat)
            return state, e, e

    right = eqx.tree_at(lambda s: s.adaptive.error, stable, MatvecError(err.M))
    got = jm.simulate_batch(lambda g: right.replace(gamma=g), 1.0, params=gammas)
    np.testing.assert_allclose(got.metrics.ise, want, rtol=1e-12)

    class Broken(MatvecError):  # its own bug, in one run as in two: shown as it is
        def step(self, d, state, inputs):
            raise ValueError("a bug of the signal's own")

    broken = eqx.tree_at(lambda s: s.adaptive.error, stable, Broken(err.M))
    with pytest.raises(ValueError, match="a bug of the signal's own"):
        jm.simulate_batch(lambda g: broken.replace(gamma=g), 1.0, params=gammas)


def test_the_error_signal_check_with_three_channels_a_state_and_under_jit():
    """`check_trailing_error` on the spacecraft (m = 3): a correct user signal passes alone,
    inside a `FilteredError` and with a state of its own (the two runs' state widened as the
    trailing layout holds it); `@` fails; under `jit` with traced plant values it still checks
    (its inputs are built from shapes), and it skips a signal whose own leaves are traced.
    (A `FilteredError` calls its inner signal without a state: the inner one is stateless.)"""
    from jaxmrac.sim import _layout

    class MatvecError(MatmulError):
        batch_trailing = True

        def step(self, d, state, inputs):
            e = self.scale * jm.ops.matvec(self.M, inputs.y - inputs.y_hat)
            return state, e, e

    class Integrating(MatvecError):  # e_law = the running sum of e (a state of shape (m,))
        def init(self, dtype=float):
            return jnp.full((self.m,), 0.5, dtype)

        def step(self, d, state, inputs):
            _, e, _ = super().step(d, state, inputs)
            return state + e, e, state + e

    class FromLeaf(MatvecError):  # a state shaped like a leaf's row (not like e): (p,)
        def init(self, dtype=float):
            return jnp.zeros(self.M.shape[1:], dtype)

        def step(self, d, state, inputs):
            _, e, _ = super().step(d, state, inputs)
            return state + inputs.y, e, e

    class MatmulDeclared(MatmulError):
        batch_trailing = True

    sc = jm.scenarios.spacecraft(chapter=2)
    M = sc.adaptive.error.M
    with_error = lambda s, e: eqx.tree_at(lambda c: c.adaptive.error, s, e)  # noqa: E731
    for err in (MatvecError(M), Integrating(M), FromLeaf(M),
                jm.control.FilteredError(MatvecError(M), 0.5),
                jm.control.FilteredError(MatvecError(M), 0.5, order=2)):  # fmt: skip
        _layout._CHECKED_ERRORS.clear()
        _layout.check_trailing_error(with_error(sc, err))  # no error
    with pytest.raises(ValueError, match="error signal MatmulDeclared declares"):
        _layout.check_trailing_error(with_error(sc, MatmulDeclared(M)))

    def traced(x0, err):  # a Monte Carlo over x0 built inside a jitted function
        _layout.check_trailing_error(with_error(sc.replace(x0=x0), err))
        return x0

    _layout._CHECKED_ERRORS.clear()
    jax.jit(lambda x0: traced(x0, MatvecError(M)))(sc.x0)
    with pytest.raises(ValueError, match="error signal MatmulDeclared declares"):
        jax.jit(lambda x0: traced(x0, MatmulDeclared(M)))(sc.x0)
    jax.jit(lambda M: traced(sc.x0, MatmulDeclared(M)))(M)  # its M traced: skipped here


def test_metric_windows_past_the_horizon_and_narrow_metric_states(stable):
    with pytest.raises(ValueError, match=r"metrics\['late'\] starts its window at t0=5 s"):
        jm.simulate(stable, 1.0, metrics={"late": jm.sim.metrics.ISE(t0=5.0)})
    with pytest.raises(ValueError, match=r"metrics\['late'\] starts its window"):
        jm.simulate_batch(lambda g: stable.replace(gamma=g), 1.0, params=jnp.ones(2),
                          metrics={"late": jm.sim.metrics.MaxAbs("u", t0=1.0)})  # fmt: skip

    class Narrow(_SumU2):  # a float32 state in a float64 run: widened, not a carry-type error
        def init(self, signals, dt):
            return jnp.zeros((), jnp.float32)

    a = jm.simulate(stable, 1.0, save=False, metrics={"u2": Narrow()}).metrics["u2"]
    b = jm.simulate(stable, 1.0, save=False, metrics={"u2": _SumU2()}).metrics["u2"]
    assert a.dtype == jnp.float64 and float(a) == float(b)


class _FullISE(jm.sim.metrics.AbstractMetric):
    """∫ |y_r - y_m|² dt by a full reduction, declared batch_trailing (wrongly): the check's test
    signals must differ for y_r and y_m, or it would see zero in both forms."""

    batch_trailing: ClassVar[bool] = True

    def init(self, signals, dt):
        return jnp.zeros((), signals.y_r.dtype)

    def update(self, state, signals, k, dt):
        e = signals.y_r - signals.y_m
        return state + dt * jnp.sum(e * e)


class _WeightedX2(jm.sim.metrics.AbstractMetric):
    """∫ Σ w_i x_i² dt with a weight array (shared by the runs): leading axes only, as
    documented."""

    batch_trailing: ClassVar[bool] = True
    w: jax.Array

    def init(self, signals, dt):
        return jnp.zeros(signals.x.shape[1:], signals.x.dtype)

    def update(self, state, signals, k, dt):
        return state + dt * jm.ops.sum0(self.w * signals.x**2)


class _MultiSine(eqx.Module):
    """A reference that sums over all axes, declared batch_trailing (wrongly)."""

    batch_trailing: ClassVar[bool] = True
    a: jax.Array
    w: jax.Array

    def __call__(self, t):
        return jnp.sum(self.a * jnp.sin(self.w * t), keepdims=True)


def test_the_trailing_checks_see_differences_of_signals_arrays_of_metrics_and_references(stable):
    gammas = jnp.array([200.0, 1000.0, 3000.0, 1500.0, 700.0])
    make = lambda g: stable.replace(gamma=g)  # noqa: E731
    # a full reduction of y_r - y_m (was not caught: the test signals were equal there)
    with pytest.raises(ValueError, match=r"metric 'e2' \(_FullISE\) declares batch_trailing"):
        jm.simulate_batch(make, 1.0, params=gammas, metrics={"e2": _FullISE()})
    # a metric's weight array meets the signal entry by entry, in any batch size (a weight of
    # shape (4,) against x of (4, runs); it was broadcast against the runs: an error here, and
    # wrong numbers for a chunk of 4)
    wm = _WeightedX2(jnp.array([3.0, 1.0, 0.5, 2.0]))
    one = jax.vmap(lambda g: jm.simulate(make(g), 1.0, save=False,
                                         metrics={"wu": wm}).metrics["wu"])(gammas)  # fmt: skip
    got = jm.simulate_batch(make, 1.0, params=gammas, metrics={"wu": wm})
    assert got.metrics["wu"].shape == (5,)
    np.testing.assert_allclose(got.metrics["wu"], one, rtol=1e-12)
    # a reference that reduces every axis is refused in the trailing layout, runs in vmap
    ref = _MultiSine(jnp.array([0.2, 0.1]), jnp.array([1.0, 3.0]))
    sine = eqx.tree_at(lambda s: s.reference, stable, ref)
    with pytest.raises(ValueError, match="the reference _MultiSine declares batch_trailing"):
        jm.simulate_batch(lambda g: sine.replace(gamma=g), 1.0, params=gammas)
    want = jax.vmap(lambda g: jm.simulate(sine.replace(gamma=g), 1.0, save=False).metrics.ise)(
        gammas
    )
    got = jm.simulate_batch(lambda g: sine.replace(gamma=g), 1.0, params=gammas, layout="vmap")
    np.testing.assert_allclose(got.metrics.ise, want, rtol=1e-12)


def test_astype_casts_numpy_leaves_and_aliases_under_jit_say_why(stable):
    # a NumPy leaf is cast too (it was left float64, and the float32 loop failed in scan)
    s = eqx.tree_at(lambda s: s.plant.b, stable, np.asarray(stable.plant.b))
    s32 = jm.sim.astype(s, jnp.float32)
    assert s32.plant.b.dtype == jnp.float32
    r32 = jm.simulate(s32, 0.5, save=False)
    r64 = jm.simulate(stable, 0.5, save=False)
    assert float(r32.metrics.ise) == pytest.approx(float(r64.metrics.ise), rel=1e-3)
    # two names of one leaf under jit: not "different values", which it cannot know
    P = {k: v for k, v in stable.parameters().items() if k in ("gamma", "gamma_W1")}
    with pytest.raises(ValueError, match="under a transform .* cannot be compared: give only one"):
        jax.jit(lambda P: stable.replace(**P).adaptive.mu)(P)
    assert float(stable.replace(**P).adaptive.channels[0].gamma) == 1000.0  # concrete: equal


def test_one_psd_for_several_outputs_is_refused():
    sc = jm.scenarios.spacecraft(3)
    one = eqx.tree_at(lambda s: s.noise, sc, jm.sim.BandLimitedWhiteNoise([2e-4]))
    with pytest.raises(ValueError, match=r"noise.psd must have shape \(3,\).*jnp.full\(3, psd\)"):
        jm.simulate(one, 0.1, jax.random.key(0))
