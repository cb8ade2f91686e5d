"""Benchmark: a 256-run flexible-spacecraft batch against the wing-rock batch, same script.

    python benchmarks/bench_spacecraft.py [--runs 256] [--t-final 60] [--repeat 10] [--no-flag]

Spacecraft: the Chapter 4 closed loop of Fig. 24 (13-state nonlinear flexible plant, model
inversion, three-channel law (4.10)/(4.18)–(4.20) with 49 + 3 + 3 basis functions, attitude
noise PSD 2e-4), vmapped over Λ ~ U[0.6, 1.4]³ and one noise key per run. Wing rock: the §2.4
loop (4 states, 7 basis functions), vmapped over ±20 % scalings of its b-coefficients. Both
60 s at dt = 0.005 (12 000 steps), float64, `save=False` (streaming metrics only), through
`jaxmrac.sim.simulate_batch`.

Rows, all in this one process:
- both systems in `simulate_batch`'s default batch-trailing layout (the target row: the issue
  asks for the spacecraft within 4× of the wing rock per run-step);
- both in ``layout="vmap"`` (``vmap`` of `simulate`, the layout before the trailing one), as the
  baseline of the same run;
- the spacecraft without noise and without its adaptive element, to show where the time goes;
- the work per step as XLA counts it (flops and transcendentals of one compiled step), so
  that the time ratio can be read against the arithmetic ratio.

By default the XLA:CPU flag that compiles the scan as one kernel is set through
`jaxmrac.configure_cpu` (docs/performance.md; one host device per core, the batch sharded over
them); `--no-flag` measures without it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=256)
    p.add_argument("--t-final", type=float, default=60.0)
    p.add_argument("--repeat", type=int, default=10)
    p.add_argument("--no-flag", action="store_true", help="do not set the single-kernel flag")
    p.add_argument("--no-parts", action="store_true", help="skip the one-core component rows")
    args = p.parse_args(argv)
    if not args.no_flag:
        import jaxmrac

        jaxmrac.configure_cpu()

    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxmrac as jm

    N, T = args.runs, args.t_final
    print(f"jax {jax.__version__}, {len(jax.devices())} {jax.devices()[0].platform} devices, "
          f"{os.cpu_count()} CPUs, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")  # fmt: skip
    print(f"batch {N} runs x {round(T / 0.005)} steps (T = {T:g} s, dt = 0.005), float64, "
          f"save=False\n")  # fmt: skip
    rows = measure(CASES, runs=N, t_final=T, repeat=args.repeat)
    ns = {(r["system"], r["layout"]): r["ns_per_run_step"] for r in rows}
    r_t = ns["spacecraft", "trailing"] / ns["wing rock", "trailing"]
    r_v = ns["spacecraft", "vmap"] / ns["wing rock", "vmap"]
    print(f"\n  ratio spacecraft / wing rock per run-step, trailing: {r_t:.1f}x (target <= 4x: "
          f"{'met' if r_t <= 4 else 'NOT met'}); vmap layout: {r_v:.1f}x")  # fmt: skip
    for name in ("wing rock", "spacecraft"):
        speed = ns[name, "vmap"] / ns[name, "trailing"]
        print(f"  {name}: trailing layout {speed:.1f}x faster than vmap")
    sc, wr, lams, keys, scales = _inputs(N)
    if not args.no_parts:
        parts(jm, sc, wr, ScaleB(wr), scales, SetLambda(sc), lams, keys, T, _timed, args.repeat)
    w_wr, w_sc = step_work(wr), step_work(sc)
    print(
        f"  work per step (XLA cost analysis of one step, one run): wing rock {w_wr[0]:.0f} "
        f"flops + {w_wr[1]:.0f} transcendentals, spacecraft {w_sc[0]:.0f} + {w_sc[1]:.0f}: "
        f"{w_sc[0] / w_wr[0]:.1f}x the flops, {w_sc[1] / max(w_wr[1], 1):.1f}x the "
        f"transcendentals"
    )
    return 0


# (system, layout) rows of `main`, in this order
CASES = (
    ("wing rock", "trailing"),
    ("spacecraft", "trailing"),
    ("wing rock", "vmap"),
    ("spacecraft", "vmap"),
    ("spacecraft, no noise", "trailing"),
    ("spacecraft, nominal only", "trailing"),
)


class SetLambda:
    """Λ of the plant per run. Each `make` is defined once: simulate_batch compiles per (make,
    structure), like jax.jit."""

    def __init__(self, system):
        self.system = system

    def __call__(self, lam):
        import equinox as eqx

        return eqx.tree_at(lambda m: m.plant.Lambda, self.system, lam)


class ScaleB:
    """The wing rock's b-coefficients scaled per run."""

    def __init__(self, system):
        self.system = system

    def __call__(self, s):
        import equinox as eqx

        return eqx.tree_at(lambda m: m.plant.b, self.system, self.system.plant.b * s)


def _timed(fn, repeat):
    """(compile s = first call - best, best s, median s, output) of `repeat` calls after one."""
    import jax
    import numpy as np

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return first - min(times), min(times), float(np.median(times)), out


def _inputs(N):
    """The systems and the seeded per-run inputs: (spacecraft, wing rock, Λ, keys, b-scalings)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxmrac as jm

    rng = np.random.default_rng(0)
    lams = jnp.asarray(rng.uniform(0.6, 1.4, size=(N, 3)))
    keys = jax.random.split(jax.random.key(0), N)
    scales = jnp.asarray(rng.uniform(0.8, 1.2, size=(N, 6)))
    sc = jm.scenarios.spacecraft(4, noise=True)
    wr = jm.scenarios.wing_rock(mu=85.0)
    return sc, wr, lams, keys, scales


def measure(cases=CASES, *, runs=256, t_final=60.0, repeat=10, verbose=True):
    """Time `cases` ((system, layout) pairs of `CASES`) on a batch of `runs` runs × `t_final` s,
    float64, save=False; one dict per case (compile and wall times in s, ns per run-step, runs
    diverged), printed as a table row as it is measured when `verbose`."""
    import numpy as np

    import jaxmrac as jm

    N, T, dt = runs, t_final, 0.005
    n_steps = round(T / dt)
    sc, wr, lams, keys, scales = _inputs(N)
    # one `make` per system, as in a study (simulate_batch compiles once per make function)
    systems = {
        "wing rock": (ScaleB(wr), scales, None),
        "spacecraft": (SetLambda(sc), lams, keys),
        "spacecraft, no noise": (SetLambda(jm.scenarios.spacecraft(4)), lams, None),
        "spacecraft, nominal only": (
            SetLambda(jm.scenarios.spacecraft(4, adaptive=False)),
            lams,
            None,
        ),
    }
    if verbose:
        print(
            f"  {'system':26s} {'layout':9s} {'compile':>8s} {'best':>9s} {'ns/run-step':>12s} "
            f"{'median':>7s}  diverged"
        )
    rows = []
    for name, layout in cases:
        make, params, k = systems[name]

        def call(make=make, params=params, k=k, layout=layout):
            return jm.sim.simulate_batch(make, T, k, params=params, layout=layout).metrics

        # a wing-rock call takes only ~35 ms: 5x the repeats, so its best is not one lucky call
        rep = repeat * (5 if name == "wing rock" else 1)
        comp, best, med, out = _timed(call, rep)
        ns = best / (N * n_steps) * 1e9
        med_ns = med / (N * n_steps) * 1e9
        div = int(np.sum(np.asarray(out.diverged)))
        rows.append(dict(system=name, layout=layout, runs=N, steps=n_steps, t_final_s=T,
                         compile_s=comp, best_s=best, median_s=med, ns_per_run_step=ns,
                         ns_per_run_step_median=med_ns, diverged=div, repeats=rep))  # fmt: skip
        if verbose:
            print(
                f"  {name:26s} {layout:9s} {comp:7.2f}s {best:8.3f}s {ns:12.1f} "
                f"{med_ns:7.1f}  {div}/{N}"
            )
    return rows


def parts(jm, sc, wr, make_wr, scales, make_sc, lams, keys, T, timed, repeat, B=64):
    """One core, one chunk of `B` runs: both closed loops, and three pieces of the spacecraft's
    step alone in a loop of their own (the plant's RK4 step, ζᵀW of the 49 × 3 block, the
    rank-one update of that block), in the batch-trailing layout the loop uses. The pieces
    alone bound the spacecraft's step from below."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxmrac.sim.integrators import integrate

    dev = jax.devices()[:1]
    n = round(T / sc.dt)
    out = {}
    for name, make, params, k in (
        ("wing rock", make_wr, scales[:B], None),
        ("spacecraft", make_sc, lams[:B], keys[:B]),
    ):

        def call(make=make, k=k, params=params):
            return jm.sim.simulate_batch(make, T, k, params=params, devices=dev).metrics

        out[name] = timed(call, repeat * (5 if name == "wing rock" else 1))[1] / (B * n) * 1e9

    rng = np.random.default_rng(0)
    plant = _batched_plant(sc.plant, jnp.asarray(rng.uniform(0.6, 1.4, (3, B))))
    s0 = jnp.broadcast_to(sc.x0[:, None], (sc.x0.shape[0], B)) + 1e-3 * rng.standard_normal(
        (sc.x0.shape[0], B)
    )
    u0 = 1e-3 * jnp.asarray(rng.standard_normal((3, B)))
    nb = sc.adaptive.n_basis(0)
    W0 = 1e-3 * jnp.asarray(rng.standard_normal((nb, 3, B)))
    z0 = jnp.asarray(rng.uniform(-1, 1, (nb, B)))
    bound = sc.divergence_bound

    # (the data are arguments of the jitted loops: closed over, they become constants that
    # XLA:CPU compiles differently)
    def rk4(s, a):
        plant, u = a
        return integrate("rk4", plant.vector_field, 0.0, s, u, sc.dt, 1, bound=bound)

    def zeta_w(c, W):  # ζᵀW, ζ changing so that nothing is hoisted
        z, acc = c
        return z * 0.9999, acc + jm.ops.vecmat(z, W)

    def update(c, z):  # αW + ζcᵀ with c changing (not read from W: that would copy W)
        W, col = c
        return 0.9999 * W + z[:, None] * col[None], col * 0.9999

    pieces = (
        ("plant RK4 step", rk4, s0, (plant, u0)),
        (f"zeta^T W ({nb} x 3)", zeta_w, (z0, jnp.zeros((3, B))), W0),
        (f"W update ({nb} x 3)", update, (W0, 1e-3 * jnp.ones((3, B))), z0),
    )
    for name, body, init, data in pieces:

        @jax.jit
        def loop(c, a, body=body):
            return jax.lax.fori_loop(0, n, lambda i, c: body(c, a), c)

        call = lambda loop=loop, init=init, data=data: loop(init, data)  # noqa: E731
        out[name] = timed(call, repeat)[1] / (B * n) * 1e9
    print(
        f"\n  one core, one chunk of {B} runs, ns per run-step (the pieces each in a loop alone):"
    )
    for name, v in out.items():
        print(f"    {name:26s} {v:7.1f}")
    floor = sum(out[p[0]] for p in pieces)
    print(
        f"  the three pieces alone: {floor:.1f} ns = {floor / out['wing rock']:.1f}x the whole "
        f"wing-rock step (the spacecraft's whole step: {out['spacecraft'] / out['wing rock']:.1f}x)"
    )


def _batched_plant(plant, lam):
    """`plant` in the batch-trailing layout: shared leaves with a trailing axis of 1, Λ batched."""
    import equinox as eqx
    import jax

    p = jax.tree_util.tree_map(lambda x: x[..., None] if eqx.is_array(x) else x, plant)
    return eqx.tree_at(lambda q: q.Lambda, p, lam)


def step_work(system):
    """(flops, transcendentals) of one compiled closed-loop step of `system` (one run)."""
    import jax

    from jaxmrac.sim import _kernel  # (private: the step itself, for XLA's cost analysis)

    key = jax.random.key(0)
    metrics = _kernel.all_metrics({})
    carry, consts = _kernel.init(system, key, metrics)
    step = jax.jit(lambda c, k: _kernel.step(system, consts, key, k, c, metrics)[0])
    cost = step.lower(carry, 1).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return float(cost.get("flops", 0.0)), float(cost.get("transcendentals", 0.0))


if __name__ == "__main__":
    sys.exit(main())
