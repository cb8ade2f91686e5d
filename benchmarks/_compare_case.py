"""One timing process of `benchmarks/compare.py` (whichever jaxmrac PYTHONPATH points at).

    python benchmarks/_compare_case.py OUT.json REPEAT QUICK ONE_CORE

Uses the public API that the versions compared share; writes ns per run-step (single run:
ns per call) and every run's ISE (as a hex string, for a bitwise comparison).
"""

from __future__ import annotations

import json
import sys
import time


def main():
    out, repeat, quick, one = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4] == "1"
    import jaxmrac as jm

    jm.configure_cpu(n_devices=1 if one else None)
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)

    def best(fn, reps):
        fn()  # compile
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            res = jax.block_until_ready(fn())
            times.append(time.perf_counter() - t0)
        return min(times), res

    ns, ise = {}, {}
    n = 1024 if quick else (512 if one else 8192)
    rng = np.random.default_rng(0)
    gamma = np.exp(rng.uniform(np.log(700.0), np.log(1400.0), n))
    # (error_bound given: the scenarios' defaults changed in issue 10, the loops did not)
    base = jm.scenarios.wing_rock(mu=85.0, error_bound=float("inf"))
    params = dict(
        gamma=gamma,
        sigma=0.05 / gamma,
        mu=rng.uniform(75.0, 87.0, n),
        b=np.asarray(base.plant.b)[None, :] * rng.uniform(0.8, 1.2, (n, 6)),
    )

    class Make:  # defined once per process: simulate_batch compiles once per function
        def __init__(self, system):
            self.system = system

        def __call__(self, p):
            s = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, self.system, p["gamma"])
            s = eqx.tree_at(lambda s: s.adaptive.channels[0].sigma, s, p["sigma"])
            s = eqx.tree_at(lambda s: s.adaptive.mu, s, p["mu"])
            return eqx.tree_at(lambda s: s.plant.b, s, p["b"])

    for name, dtype in (("float64", jnp.float64), ("float32", jnp.float32)):
        make = Make(jm.sim.astype(base, dtype))
        p = {k: jnp.asarray(v, dtype) for k, v in params.items()}
        t, res = best(lambda make=make, p=p: jm.sim.simulate_batch(make, 30.0, params=p), repeat)
        ns[f"wing rock N={n}, {name}"] = t / (n * 6000) * 1e9
        ise[f"wing rock {name}"] = [float(x).hex() for x in np.asarray(res.ise)]

    t, res = best(lambda: jm.simulate(base, 30.0), 4 * repeat)
    ns["single run, wing rock, histories"] = t * 1e9
    ise["single"] = [float(res.ise).hex()]

    sc = jm.scenarios.spacecraft(4, noise=True, error_bound=float("inf"))
    N = 64 if quick or one else 256
    lams = jnp.asarray(rng.uniform(0.6, 1.4, size=(N, 3)))
    keys = jax.random.split(jax.random.key(0), N)

    class SetLambda:
        def __call__(self, lam):
            return eqx.tree_at(lambda m: m.plant.Lambda, sc, lam)

    mk = SetLambda()
    t, res = best(lambda: jm.sim.simulate_batch(mk, 60.0, keys, params=lams), repeat)
    ns[f"spacecraft Ch. 4 N={N}"] = t / (N * 12000) * 1e9
    ise["spacecraft"] = [float(x).hex() for x in np.asarray(res.ise)]
    with open(out, "w") as f:
        json.dump(dict(ns=ns, ise=ise, jaxmrac=jm.__file__), f)
    print(f"{jm.__file__}: " + ", ".join(f"{k} {v:.2f}" for k, v in ns.items()), flush=True)


if __name__ == "__main__":
    main()
