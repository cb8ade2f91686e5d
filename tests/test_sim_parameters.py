"""Named parameters: `ClosedLoop.parameters()` and `.replace()`, under jit, vmap and grad, equal
`eqx.tree_at` on the leaf they name."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_trees_equal, spacecraft

import jaxmrac as jm

WING_ROCK_NAMES = {
    "gamma", "sigma", "mu", "gamma_W1", "sigma_W1", "M", "b", "d0", "Lambda", "F", "G",
    "delta_gain", "xd_gain", "Kx", "Kr", "L", "r", "x0", "xhat0", "divergence_bound",
    "error_bound",
}  # fmt: skip


@pytest.fixture(scope="module")
def wr():
    return jm.scenarios.wing_rock(mu=85.0)


def test_names_and_values(wr):
    p = wr.parameters()
    assert set(p) == WING_ROCK_NAMES
    assert p["gamma"] is wr.adaptive.channels[0].gamma and p["gamma_W1"] is p["gamma"]
    assert p["Lambda"] is wr.plant.d0 is p["d0"]
    assert float(p["mu"]) == 85.0 and p["b"].shape == (6,)
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-5).parameters()
    assert set(noisy) == WING_ROCK_NAMES | {"noise_psd"}
    sc4 = spacecraft(4, noise=True, filtered=True).parameters()
    for name in ("gamma_W1", "gamma_W2", "gamma_d", "sigma_W1", "sigma_W2", "sigma_d", "tau",
                 "Lambda", "J", "delta", "mode_frequencies", "mode_damping", "noise_psd", "r"):  # fmt: skip
        assert name in sc4, name
    assert "tau" not in spacecraft(2).parameters()  # no filter: no time constant to set


def test_replace_round_trip(wr):
    p = wr.parameters()
    same = wr.replace(**{k: v for k, v in p.items() if k not in ("gamma_W1", "sigma_W1", "d0")})
    assert_trees_equal(same, wr)
    new = wr.replace(gamma=500.0, Lambda=0.8, b=np.arange(6.0))
    assert float(new.adaptive.channels[0].gamma) == 500.0 and float(new.plant.d0) == 0.8
    np.testing.assert_array_equal(new.parameters()["b"], np.arange(6.0))
    assert new.adaptive.channels[0].gamma.dtype == wr.adaptive.channels[0].gamma.dtype


@pytest.mark.parametrize(
    "name,where,values",
    [
        ("gamma", lambda s: s.adaptive.channels[0].gamma, [500.0, 1000.0, 1500.0]),
        ("Lambda", lambda s: s.plant.d0, [0.6, 1.0, 1.4]),
        ("mu", lambda s: s.adaptive.mu, [60.0, 70.0, 85.0]),
    ],
)
def test_vmap_by_name_equals_tree_at(wr, name, where, values):
    v = jnp.asarray(values)
    by_name = lambda x: jm.simulate(wr.replace(**{name: x}), 0.5, save=False).metrics
    by_leaf = lambda x: jm.simulate(eqx.tree_at(where, wr, x), 0.5, save=False).metrics
    assert_trees_equal(jax.vmap(by_name)(v), jax.vmap(by_leaf)(v))


def test_grad_and_jit_by_name_equal_tree_at(wr):
    where = lambda s: s.adaptive.channels[0].gamma
    by_name = lambda x: jm.simulate(wr.replace(gamma=x), 0.5, save=False).metrics.ise
    by_leaf = lambda x: jm.simulate(eqx.tree_at(where, wr, x), 0.5, save=False).metrics.ise
    g_name, g_leaf = jax.grad(by_name)(1000.0), jax.grad(by_leaf)(1000.0)
    assert np.isfinite(float(g_name)) and float(g_name) != 0.0
    assert float(g_name) == float(g_leaf)
    assert float(jax.jit(by_name)(700.0)) == float(jax.jit(by_leaf)(700.0))


def test_replace_in_a_batch_by_name(wr):
    make = lambda p: wr.replace(gamma=p["gamma"], b=p["b"])
    p = dict(gamma=jnp.array([800.0, 1200.0]), b=wr.plant.b * jnp.array([[0.9], [1.1]]))
    got = jm.simulate_batch(make, 1.0, params=p)
    want = jax.vmap(lambda q: jm.simulate(make(q), 1.0, save=False))(p)
    np.testing.assert_allclose(got.ise, want.ise, rtol=1e-12)


def test_replace_bad_input(wr):
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['gama'\]; this system has:"):
        wr.replace(gama=1.0)
    with pytest.raises(ValueError, match="gamma and gamma_W1 name the same leaf"):
        wr.replace(gamma=1.0, gamma_W1=2.0)
    with pytest.raises(ValueError, match=r"b must have shape \(6,\)"):
        wr.replace(b=np.zeros(5))
    with pytest.raises(ValueError, match="gamma must be a finite number >= 0"):
        wr.replace(gamma=-3.0)
    with pytest.raises(ValueError, match="Lambda must be a finite number > 0"):
        wr.replace(Lambda=0.0)
    with pytest.raises(ValueError, match="Lambda must be a finite number > 0"):
        spacecraft(4).replace(Lambda=(1.0, -0.5, 1.0))
    assert np.isinf(float(wr.replace(mu=np.inf).adaptive.mu))  # inf switches the μ-term off


def test_a_name_claimed_by_two_components_is_an_error(wr):
    class Named(jm.plants.WingRock):
        def parameters(self):
            return {"L": jm.Parameter(lambda p: p.d0, "positive", "a clash with the observer")}

    s = eqx.tree_at(lambda m: m.plant, wr, Named())
    msg = r"parameter name\(s\) \['L'\] belong to both the plant and the observer"
    with pytest.raises(ValueError, match=msg):
        s.parameters()
    with pytest.raises(ValueError, match=msg):  # and at once when the loop is built
        jm.ClosedLoop(Named(), wr.nominal, wr.observer, wr.reference, wr.Cr, wr.x0, wr.xhat0,
                      wr.dt, adaptive=wr.adaptive)  # fmt: skip


def test_two_names_of_one_leaf_with_the_same_value(wr):
    # gamma and gamma_W1 (and d0, Lambda) name one leaf: equal values are one value
    a = wr.replace(gamma=jnp.asarray(2.0), gamma_W1=jnp.asarray(2.0))
    assert float(a.adaptive.channels[0].gamma) == 2.0
    b = wr.replace(**{k: v + 0 for k, v in wr.parameters().items()})  # a copy of every value
    assert eqx.tree_equal(b, wr)
    with pytest.raises(ValueError, match="gamma and gamma_W1 name the same leaf with different"):
        wr.replace(gamma=2.0, gamma_W1=3.0)
    for bad in ("3", True):  # not silently 3.0 or 1.0
        with pytest.raises(ValueError, match="gamma must be a number or an array"):
            wr.replace(gamma=bad)


def test_units_of_the_names_and_the_metrics(wr):
    # by hand from the thesis' equations: d0 u is a roll acceleration of an aileron angle
    # (2.65), J in kg m² (2.77), δᵀδ has J's unit (2.75)-(2.76), the pseudo control
    # u1 = Q̄ J⁻¹ τ of Ch. 4 is in 1/s², q is a pure number, h in ft (inferred, App. A)
    u = wr.units()
    assert (u["d0"], u["Lambda"], u["r"], u["error_bound"]) == ("1/s²", "1/s²", "rad", "rad")
    assert (u["ise"], u["sum_du2"], u["control_rate_rms"]) == ("rad² s", "rad²/s²", "rad/s")
    assert u["gamma"] == u["mu"] == u["b"] == ""  # a gain's unit depends on the basis
    assert jm.scenarios.wing_rock(noise_psd=1e-6).units()["noise_psd"] == "rad²/Hz"
    sc2, sc3, sc4 = (jm.scenarios.spacecraft(c) for c in (2, 3, 4))
    assert (sc2.units()["J"], sc2.units()["delta"]) == ("kg m²", "kg^½ m")
    assert sc2.units()["ise"] == "s" and sc2.units()["control_rate_rms"] == "N m/s"
    assert sc3.units()["tau"] == "s" and sc3.units()["noise_psd"] == "1/Hz"
    assert sc4.units()["max_abs_u"] == "1/s²"
    assert sc4.units()["control_rate_rms"] == "(1/s²)/s"
    assert sc4.units()["sum_du2"] == "(1/s²)²/s²"
    uav = jm.scenarios.flexible_uav().units()
    assert (uav["r"], uav["ise"], uav["max_abs_u"]) == ("ft", "ft² s", "")  # inputs mix units
    builtin = {m for m in jm.montecarlo.METRICS if m != "status"}
    assert set(u) == set(wr.parameters()) | builtin | {"sum_du2"}


def _with_parameters(wr, params=None, **units):
    """`wr` rebuilt around a wing rock whose parameters() is `params` (and plant units)."""

    class Plant(jm.plants.WingRock):
        def parameters(self):
            return params if params is not None else super().parameters()

    for k, v in units.items():
        setattr(Plant, k, v)
    return jm.ClosedLoop(Plant(), wr.nominal, wr.observer, wr.reference, wr.Cr, wr.x0,
                         wr.xhat0, wr.dt, adaptive=wr.adaptive)  # fmt: skip


def test_a_mistaken_parameters_is_an_error_when_the_loop_is_built(wr):
    P = jm.Parameter
    for params, msg in (
        ([("k", None)], r"parameters\(\) must return a dict"),
        ({"k": (lambda p: p.d0, "positive", "d")}, "must map each name to a jaxmrac.Parameter"),
        ({"k": P(lambda p: p.d0, "postive", "d")}, r"range must be one of \['nonnegative'"),
        ({"k": P(lambda p: p.d0, "1/s²", "d")}, "range must be one of"),  # (arguments swapped)
        ({"k": P(lambda p: 2 * p.d0, "positive", "d")}, "not a value computed from it"),
        ({"k": P(lambda p: p.n_x, "positive", "d")}, "a static field or a constant"),
        ({"k": P("d0", "positive", "d")}, "getter must return an array field"),
        ({"k": P(lambda p: p.d0, "positive", "d", unit=5)}, "unit must be a string, got 5"),
    ):
        with pytest.raises(ValueError, match=msg):
            _with_parameters(wr, params)
    with pytest.raises(ValueError, match=r"the plant's output_unit must be a string .*, got 7"):
        _with_parameters(wr, output_unit=7)


def test_an_integer_leaf_cannot_be_a_parameter(wr):
    # replace casts a value to its leaf's dtype: an integer leaf would silently round every
    # sampled value (1.2, 1.5 and 1.9 all run as 1) and give a zero gradient
    class IntGain(jm.plants.WingRock):
        def parameters(self):
            return {"k": jm.Parameter(lambda p: p.k, "positive", "an integer leaf")}

    class WithK(IntGain):
        k: jax.Array

        def __init__(self):
            super().__init__()
            self.k = jnp.asarray(1)  # (an int: 1.0 would be right)

    with pytest.raises(ValueError, match=r"parameter 'k' is a int\d+ array: make it a float"):
        jm.ClosedLoop(WithK(), wr.nominal, wr.observer, wr.reference, wr.Cr, wr.x0, wr.xhat0,
                      wr.dt, adaptive=wr.adaptive)  # fmt: skip


def test_a_user_pytree_that_converts_its_leaves_still_builds(wr):
    # the parameter check evaluates the getters on the system's structure with position
    # markers for leaves; a registered dataclass whose __post_init__ converts its fields
    # (float()) cannot hold them, and falls back to plain indices
    import dataclasses
    import functools

    @functools.partial(jax.tree_util.register_dataclass, data_fields=["r0"], meta_fields=[])
    @dataclasses.dataclass
    class Ref:
        r0: object

        def __post_init__(self):
            self.r0 = jnp.atleast_1d(jnp.asarray(self.r0, dtype=float))

        def __call__(self, t):
            return self.r0

    loop = jm.ClosedLoop(wr.plant, wr.nominal, wr.observer, Ref(1.0), wr.Cr, wr.x0, wr.xhat0,
                         wr.dt, adaptive=wr.adaptive)  # fmt: skip
    assert float(loop.parameters()["gamma"]) == float(wr.parameters()["gamma"])
    assert loop.infinite_leaves() == wr.infinite_leaves()  # (what every simulate reads)
