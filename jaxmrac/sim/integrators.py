r"""Integration of the plant over one controller sample with the input held (ZOH).

Default: classical fixed-step RK4 with `n_substeps` substeps of $\Delta t / n$ (4th order; see
`tests/test_sim_simulate.py` for the measured order against `expm` on a linear plant). Any
diffrax solver can be chosen instead; it then takes the same `n_substeps` constant steps.

`integrate` evaluates the vector field at the state clipped to the divergence bound. For a
state inside the bound this changes nothing; it keeps every RK stage finite when one step
leaves the bound, so that the step which flags a diverging run cannot overflow to inf — whose
zero-weighted cotangent would otherwise turn the batch's gradient into NaN (0 · inf).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..ops import materialize


def rk4_step(f, t, s, u, dt, n_substeps: int):
    """Advance $\\dot s = f(t, s, u)$ from `t` to `t + dt` with `u` held, by RK4."""
    h = dt / n_substeps

    def one(i, s):
        ti = t + i * h
        k1 = f(ti, s, u)
        k2 = f(ti + 0.5 * h, s + 0.5 * h * k1, u)
        k3 = f(ti + 0.5 * h, s + 0.5 * h * k2, u)
        k4 = f(ti + h, s + h * k3, u)
        return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    if n_substeps == 1:
        return one(0, s)
    return jax.lax.fori_loop(0, n_substeps, one, s)


def diffrax_step(solver, f, t, s, u, dt, n_substeps: int):
    """Advance with a diffrax `solver` and `n_substeps` constant steps, `u` held."""
    import diffrax  # (lazily: a third of a second of import time, for the rk4 default too)

    term = diffrax.ODETerm(lambda t, y, args: f(t, y, args))
    sol = diffrax.diffeqsolve(
        term,
        solver,
        t0=t,
        t1=t + dt,
        dt0=None,
        y0=s,
        args=u,
        stepsize_controller=diffrax.StepTo(t + dt * jnp.linspace(0.0, 1.0, n_substeps + 1)),
        saveat=diffrax.SaveAt(t1=True),
        max_steps=n_substeps,
    )
    return sol.ys[0]


def integrate(integrator, f, t, s, u, dt, n_substeps: int, bound=None):
    """One controller sample of the plant; `bound` clips the state the vector field sees."""
    f_raw = f
    clip = (lambda s: s) if bound is None else (lambda s: jnp.clip(s, -bound, bound))
    # The stage's state is computed once on batch-trailing arrays (`jaxmrac.ops.materialize`):
    # XLA:CPU otherwise recomputes s + h k (and its clip) in every fusion that reads a
    # component of it (`docs/performance.md`, session 3).
    f = lambda t, s, u: f_raw(t, materialize(clip(s), 1), u)
    if integrator == "rk4":
        return rk4_step(f, t, s, u, dt, n_substeps)
    return diffrax_step(integrator, f, t, s, u, dt, n_substeps)


def _check_integrator(integrator):
    r"""'rk4', or a diffrax solver that can take `n_substeps` fixed steps of an ODE: tried once
    per solver on $\dot s = u - s$ (abstractly, nothing runs), so that a solver diffrax would
    refuse inside the first simulation (an SDE solver, an implicit one without tolerances) is
    refused here, with diffrax's reason."""
    if isinstance(integrator, str) and integrator == "rk4":
        return
    import diffrax

    if not isinstance(integrator, diffrax.AbstractSolver):
        raise ValueError(
            f"integrator must be 'rk4' or a diffrax solver instance (e.g. diffrax.Tsit5()), "
            f"got {integrator!r}"
        )
    try:
        key = (type(integrator), hash(integrator))
    except TypeError:  # (a solver with an unhashable field: tried every time)
        key = None
    if key is not None and key in _SOLVERS_OK:
        return
    f = lambda t, s, u: u - s
    z = jax.ShapeDtypeStruct((1,), jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    try:
        jax.eval_shape(lambda s: diffrax_step(integrator, f, 0.0, s, s, 0.01, 1), z)
    except Exception as err:  # (diffrax's own errors: ValueError, TermAndSolverIncompatible)
        lines = str(err).strip().splitlines()
        reason = lines[0] if lines else type(err).__name__
        if reason.startswith("Terms are not compatible"):
            reason = "its terms are not one ODE's (it solves SDEs or split, multi-term systems)"
        raise ValueError(
            f"integrator={type(integrator).__name__}() cannot take fixed steps of the plant's "
            f"ODE: {reason}. Use an explicit ODE solver (diffrax.Tsit5(), "
            "diffrax.Heun(), ...), or give an implicit one tolerances, e.g. "
            "diffrax.Kvaerno3(root_finder=diffrax.VeryChord(rtol=1e-8, atol=1e-8))"
        ) from None
    if key is not None:
        _SOLVERS_OK.add(key)


#: the hashes of the diffrax solvers `_check_integrator` found to step an ODE
_SOLVERS_OK: set = set()
