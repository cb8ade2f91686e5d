"""Benchmark: a 256-run flexible-spacecraft batch against the wing-rock batch, same script.

    python benchmarks/bench_spacecraft.py [--runs 256] [--t-final 60] [--repeat 3] [--no-flag]

Spacecraft: the Chapter 4 closed loop of Fig. 24 (13-state nonlinear flexible plant, model
inversion, three-channel law (4.10)/(4.18)–(4.20) with 49 + 3 + 3 basis functions, attitude
noise PSD 2e-4), vmapped over Λ ~ U[0.6, 1.4]³ and one noise key per run. Wing rock: the §2.4
loop (4 states, 7 basis functions), vmapped over ±20 % scalings of its b-coefficients. Both
60 s at dt = 0.005 (12 000 steps), float64, `save=False` (streaming metrics only).

Reported: compile time, best-of-`repeat` wall time, ns per run-step, and the ratio
spacecraft / wing rock per run-step. By default the XLA:CPU flag that compiles the scan as one
kernel is set through `jaxmrac.configure_cpu` (DESIGN.md §6; one host device per core, the batch
sharded over them by `jaxmrac.sim.simulate_batch`); `--no-flag` measures without it.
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
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--no-flag", action="store_true", help="do not set the single-kernel flag")
    p.add_argument(
        "--breakdown", action="store_true", help="also time the pieces of one spacecraft step"
    )
    args = p.parse_args(argv)
    if not args.no_flag:
        import jaxmrac

        jaxmrac.configure_cpu()

    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import jaxmrac as jm
    from jaxmrac.scenarios.spacecraft import spacecraft

    N, T, dt = args.runs, args.t_final, 0.005
    n_steps = round(T / dt)
    rng = np.random.default_rng(0)

    sc = spacecraft(4, noise=True)
    lams = jnp.asarray(rng.uniform(0.6, 1.4, size=(N, 3)))
    keys = jax.random.split(jax.random.key(0), N)

    # `make` is defined once: simulate_batch compiles per (make, structure), like jax.jit
    def sc_make(lam):
        return eqx.tree_at(lambda m: m.plant.Lambda, sc, lam)

    def sc_batch(lams, keys):
        return jm.sim.simulate_batch(sc_make, T, keys, params=lams).metrics

    wr = jm.scenarios.wing_rock(mu=85.0)
    scales = jnp.asarray(rng.uniform(0.8, 1.2, size=(N, 6)))

    def wr_make(sc_):
        return eqx.tree_at(lambda m: m.plant.b, wr, wr.plant.b * sc_)

    def wr_batch(scales):
        return jm.sim.simulate_batch(wr_make, T, params=scales).metrics

    def timed(fn, *a):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*a))
        compile_s = time.perf_counter() - t0
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(*a))
            best = min(best, time.perf_counter() - t0)
        return compile_s, best, out

    print(f"jax {jax.__version__}, {jax.devices()[0].platform}, {os.cpu_count()} CPUs, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")  # fmt: skip
    print(f"batch {N} runs x {n_steps} steps (T = {T:g} s, dt = {dt}), float64, save=False")
    rows = {}
    for name, fn, a in (("wing rock", wr_batch, (scales,)), ("spacecraft", sc_batch, (lams, keys))):
        c, best, out = timed(fn, *a)
        ns = best / (N * n_steps) * 1e9
        rows[name] = ns
        div = int(np.sum(np.asarray(out.diverged)))
        print(
            f"  {name:11s} compile+first {c:6.2f} s   best {best:7.3f} s   "
            f"{ns:8.1f} ns/run-step   diverged {div}/{N}"
        )
    ratio = rows["spacecraft"] / rows["wing rock"]
    print(f"  ratio spacecraft / wing rock per run-step: {ratio:.2f}x (target <= 4x)")
    if args.breakdown:
        _breakdown(sc, N)
    return 0


def _breakdown(sc, N, K=2000):
    """ns per run-step of the pieces of one spacecraft step, each in its own batched loop."""
    import jax
    import jax.numpy as jnp

    from jaxmrac.sim.integrators import rk4_step

    a, dl, plant = sc.adaptive, sc.adaptive.delay_line, sc.plant

    def timeit(name, body, carry):
        f = jax.jit(lambda c: jax.lax.fori_loop(0, K, body, c))
        jax.block_until_ready(f(carry))
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(f(carry))
            best = min(best, time.perf_counter() - t0)
        print(f"    {name:34s} {best / (N * K) * 1e9:8.1f} ns/run-step")

    print("  breakdown (each piece alone, batched the same way):")
    x0 = jnp.broadcast_to(sc.x0, (N, plant.n_state)) + 0.01
    u = jnp.full((3,), 0.1)
    timeit(
        "plant RK4 (13 states)",
        lambda k, x: jax.vmap(lambda s: rk4_step(plant.vector_field, 0.0, s, u, sc.dt, 1))(x),
        x0,
    )
    keys = jax.random.split(jax.random.key(0), N)
    timeit(
        "sensor noise (threefry fold_in + normal)",
        lambda k, c: c + jax.vmap(lambda kk: sc.noise.sample(kk, k, sc.dt))(keys),
        jnp.zeros((N, 3)),
    )
    y0 = jnp.full((N, 3), 0.1)

    def dl_body(k, c):
        buf, acc = c
        buf = jax.vmap(lambda b, y: dl.push(b, k, y, y))(buf, y0 + 1e-9 * acc)
        xi = jax.vmap(lambda b: dl.taps(b, k))(buf)
        return buf, acc + xi[:, :3]

    timeit(
        f"delay line push + taps ({dl.n_regressors})",
        dl_body,
        (jnp.zeros((N, dl.n_buf, 6)), jnp.zeros((N, 3))),
    )
    basis = a.channels[0].basis
    timeit(
        f"delay-line basis ({basis.n_inputs} sigmoids)",
        lambda k, xi: xi + 1e-9 * jax.vmap(basis)(xi)[:, 1:],
        jnp.full((N, basis.n_inputs), 0.1),
    )
    W0 = tuple(jnp.zeros((N,) + w.shape) for w in a.init_weights())
    zs = tuple(jnp.full((N, w.shape[1]), 0.1) for w in W0)

    def w_body(k, c):
        W, e = c
        u_ad = jax.vmap(a.output)(W, zs)
        dW = jax.vmap(a.weight_derivative)(W, zs, e + 1e-6 * u_ad)
        return tuple(w + sc.dt * d for w, d in zip(W, dW)), e

    n_w = sum(w.shape[1] * w.shape[2] for w in W0)
    timeit(f"u_ad + weight update ({n_w} weights)", w_body, (W0, jnp.full((N, 3), 0.01)))


if __name__ == "__main__":
    sys.exit(main())
