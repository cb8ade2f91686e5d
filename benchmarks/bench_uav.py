"""Benchmark: the flexible-UAV surrogate (Ch. 5) batch against the wing-rock batch, same script.

    python benchmarks/bench_uav.py [--runs 64 256] [--t-final 10] [--repeat 3] [--no-flag]

UAV: the 45-state surrogate (`jaxmrac.plants.flexible_uav`, 9-state rigid model + 36 states
of 29 matched modes) with the Ch. 5 adaptive element of Fig. 29: 300 basis functions (44 taps of the 4
measured outputs, 41 of the 3 inputs, bias) × 3 inputs = 900 weights, zoh weight rule,
dt = 0.004 s; vmapped over the coupling gain k ~ U[0, 0.01] (all runs bounded). Wing rock: the
§2.4 loop (4 states, 7 basis functions × 1 input), vmapped over ±20 % scalings of its
b-coefficients, dt = 0.005 s. float64, `save=False`, through `jaxmrac.sim.simulate_batch`,
both batch layouts.

Printed: compile time (first call minus the best), ns per run-step, and ns per run-step and
weight for both systems, so the ratio says what a weight costs in the big element against the
small one.
"""

from __future__ import annotations

import argparse
import os
import time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, nargs="+", default=[64, 256])
    p.add_argument("--t-final", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--no-flag", action="store_true", help="do not set the single-kernel flag")
    args = p.parse_args(argv)
    if not args.no_flag:
        import jaxmrac

        jaxmrac.configure_cpu()

    import jax

    jax.config.update("jax_enable_x64", True)
    rows = measure(args.runs, t_final=args.t_final, repeat=args.repeat)
    per_weight = {(r["system"], r["runs"], r["layout"]): r["ns_per_run_step_weight"] for r in rows}
    for N in args.runs:
        for layout in ("trailing", "vmap"):
            r = per_weight["UAV 45-sur.", N, layout] / per_weight["wing rock", N, layout]
            print(f"  {N} runs, {layout}: UAV / wing rock per weight updated = {r:.2f}x")
    return 0


def _weights(system):
    import numpy as np

    return sum(int(np.prod(w.shape)) for w in system.adaptive.init_weights())


def measure(runs=(64, 256), *, t_final=10.0, repeat=3, layouts=("trailing", "vmap"),
            systems=("wing rock", "UAV 45-sur."), verbose=True):  # fmt: skip
    """Time the wing rock and the UAV surrogate batches of each size in `runs`, each layout in
    `layouts`, float64, save=False; one dict per row (compile and best wall time in s, ns per
    run-step and per run-step and weight, runs diverged), printed as it is measured when
    `verbose`."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxmrac as jm

    T = t_final
    uav = jm.scenarios.flexible_uav("45-surrogate", coupling=0.01)
    wr = jm.scenarios.wing_rock(mu=85.0)

    class SetCoupling:  # defined once: simulate_batch compiles per (make, structure)
        def __call__(self, k):
            return uav.replace(coupling=k)

    class ScaleB:
        def __call__(self, s):
            return eqx.tree_at(lambda m: m.plant.b, wr, wr.plant.b * s)

    def timed(fn, repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn())
            times.append(time.perf_counter() - t0)
        return first - min(times), min(times), out

    if verbose:
        print(f"jax {jax.__version__}, {len(jax.devices())} {jax.devices()[0].platform} devices, "
              f"{os.cpu_count()} CPUs, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")  # fmt: skip
        print(f"T = {T:g} s, float64, save=False; UAV {_weights(uav)} weights, "
              f"{uav.plant.n_state} plant states; wing rock {_weights(wr)} weights\n")  # fmt: skip
        print(f"  {'system':12s} {'runs':>5s} {'layout':9s} {'compile':>8s} {'best':>8s} "
              f"{'ns/run-step':>12s} {'ns/(step*weight)':>17s}  diverged")  # fmt: skip
    rng = np.random.default_rng(0)
    makes = {"wing rock": (ScaleB(), wr), "UAV 45-sur.": (SetCoupling(), uav)}
    rows = []
    for N in runs:
        params = {
            "UAV 45-sur.": jnp.asarray(rng.uniform(0.0, 0.01, N)),
            "wing rock": jnp.asarray(rng.uniform(0.8, 1.2, size=(N, 6))),
        }
        for name in systems:
            make, system = makes[name]
            n_steps = round(T / system.dt)
            for layout in layouts:

                def call(make=make, params=params[name], layout=layout):
                    return jm.sim.simulate_batch(make, T, params=params, layout=layout).metrics

                rep = repeat * (5 if name == "wing rock" else 1)
                comp, best, out = timed(call, rep)
                ns = best / (N * n_steps) * 1e9
                npw = ns / _weights(system)
                div = int(np.sum(np.asarray(out.diverged)))
                rows.append(dict(system=name, runs=N, layout=layout, steps=n_steps, t_final_s=T,
                                 weights=_weights(system), compile_s=comp, best_s=best,
                                 ns_per_run_step=ns, ns_per_run_step_weight=npw, diverged=div,
                                 repeats=rep))  # fmt: skip
                if verbose:
                    print(f"  {name:12s} {N:5d} {layout:9s} {comp:7.2f}s {best:7.3f}s {ns:12.1f} "
                          f"{npw:17.3f}  {div}/{N}")  # fmt: skip
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
