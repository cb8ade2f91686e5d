"""`jm.sim.SaveAt`: the caller chooses what is recorded, and the numbers do not change."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import spacecraft

import jaxmrac as jm
from jaxmrac.sim import SaveAt, Signals


def test_saveat_records_the_chosen_signals_only():
    sys = spacecraft(4)
    full = jm.simulate(sys, 1.0)
    some = jm.simulate(sys, 1.0, save=SaveAt(every=10, signals=("y", "u_ad", "u_prev")))
    assert some.u is None and some.W is None and some.x is None and some.t is None
    assert some.y.shape == (20, 3) and some.u_ad.shape == (20, 3)
    np.testing.assert_array_equal(some.y, full.y[::10])
    np.testing.assert_array_equal(some.u_ad, full.u_ad[::10])
    # u_prev is u one sample late (and 0 at t = 0)
    np.testing.assert_array_equal(some.u_prev[1:], full.u[9:-1:10])
    assert float(jnp.max(jnp.abs(some.u_prev[0]))) == 0.0
    # the metrics do not depend on what is saved
    assert float(some.metrics.ise) == float(full.metrics.ise)
    # every signal but u_prev by default, with the same names as `Signals`
    for name in Signals._fields:
        assert (getattr(full, name) is None) == (name == "u_prev")
    # a single name, and the interval from save_every
    one = jm.simulate(sys, 1.0, save=SaveAt(signals="W"), save_every=10)
    assert len(one.W) == 3 and one.W[0].shape[0] == 20 and one.y is None
    np.testing.assert_array_equal(one.W[2], full.W[2][::10])


def test_saveat_bad_input():
    with pytest.raises(ValueError, match=r"SaveAt signals \['speed'\] are not signals"):
        SaveAt(signals=("y", "speed"))
    with pytest.raises(ValueError, match="SaveAt.every must be a positive int"):
        SaveAt(every=0)
    sys = jm.scenarios.wing_rock(mu=85.0)
    with pytest.raises(ValueError, match="disagree"):
        jm.simulate(sys, 1.0, save=SaveAt(every=10), save_every=4)
    with pytest.raises(ValueError, match="save must be True, False or a jaxmrac.sim.SaveAt"):
        jm.simulate(sys, 1.0, save="y")
    # NumPy integers are ints
    res = jm.simulate(sys, 1.0, save=SaveAt(every=np.int64(10)), save_every=np.int64(10))
    assert res.y.shape == (20, 1)
