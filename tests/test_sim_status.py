"""`jm.sim.Status`: each cause of a stop produced on purpose, alone and side by side in a batch."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxmrac as jm
from jaxmrac.sim import Status

T = 10.0


def _nominal(**kw):
    """The wing rock's nominal loop with Δ and x_d: it drifts away and diverges (Fig. 9);
    without the scenario's error bound unless one is given."""
    return jm.scenarios.wing_rock(adaptive=False, **{"error_bound": np.inf, **kw})


def _run(system):
    return jm.simulate(system, T, save=False, save_every=50).metrics


def test_each_cause():
    free = _run(_nominal())
    assert int(free.status) == Status.state_bound and bool(free.diverged)
    # the same run with a 10 degree error bound: flagged for the error, earlier
    err = _run(_nominal(error_bound=float(np.radians(10.0))))
    assert int(err.status) == Status.error_bound
    assert float(err.t_diverged) < float(free.t_diverged)
    # without a usable state bound the state overflows: RK4 of φ³ reaches inf, then NaN
    inf = _run(_nominal(divergence_bound=float("inf")))
    assert int(inf.status) == Status.non_finite
    # a bounded run
    ok = _run(jm.scenarios.wing_rock(mu=85.0))
    assert int(ok.status) == Status.ok and not bool(ok.diverged)
    assert np.isinf(float(ok.t_diverged))


def test_scenario_default_error_bound_flags_a_lost_wing_rock():
    """The scenario's default bound (60° off the reference model) stops the drifting nominal
    loop for the error, before its state reaches the state bound."""
    lost = _run(jm.scenarios.wing_rock(adaptive=False))
    free = _run(_nominal())
    assert int(lost.status) == Status.error_bound
    assert float(lost.t_diverged) < float(free.t_diverged)
    assert float(lost.max_abs_error) <= np.pi / 3  # (the samples before the trip)


def test_non_finite_weights_are_reported_as_non_finite():
    """A weight that turns non-finite (the bound check of `AdaptiveElement.advance`) while the
    state stays well inside its bound: with γ = 1.7e308 (finite, so a valid input) the first
    update with a non-zero error overflows, while u still uses the finite Ŵ before it."""
    s = jm.scenarios.wing_rock(mu=85.0)
    s = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, s, jnp.asarray(1.7e308))
    res = jm.simulate(s, 1.0)
    assert int(res.metrics.status) == Status.non_finite
    assert float(res.metrics.t_diverged) == 2 * s.dt
    assert float(np.max(np.abs(res.x))) < 1.0


def test_causes_side_by_side_in_a_batch_in_both_layouts():
    base = _nominal(error_bound=float(np.radians(10.0)))

    def make(p):
        return base.replace(error_bound=p["eb"], divergence_bound=p["db"], delta_gain=p["dg"])

    p = dict(
        eb=jnp.array([np.radians(10.0), np.inf, np.inf, np.inf]),
        db=jnp.array([1e4, 1e4, np.inf, 1e4]),
        dg=jnp.array([1.0, 1.0, 1.0, 0.0]),  # the last: the linear model, tracks
    )
    want = [Status.error_bound, Status.state_bound, Status.non_finite, Status.ok]
    for layout in ("trailing", "vmap"):
        m = jm.simulate_batch(make, T, params=p, layout=layout, save_every=50).metrics
        assert list(np.asarray(m.status)) == want, layout
        assert list(np.asarray(m.diverged)) == [True, True, True, False]
        np.testing.assert_array_equal(Status.names(m.status), [s.name for s in want])
    one = jax.vmap(lambda q: _run(make(q)))(p)
    assert list(np.asarray(one.status)) == want


def test_status_messages():
    for s in Status:
        assert isinstance(s.message, str) and s.message
    assert Status.names([0, 2, 4]).tolist() == ["ok", "non_finite", "non_finite_input"]
