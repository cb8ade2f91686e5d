"""Benchmark: the Chapter 4 flexible-spacecraft batch, jaxmrac against a hand-written Numba loop.

    python benchmarks/bench_spacecraft_numba.py [--runs 10000] [--t-final 60] [--repeat 2]

The closed loop is `jaxmrac.scenarios.spacecraft(4)` with noise off (the "spacecraft, no
noise" row of `bench_spacecraft.py`): the 13-state nonlinear flexible plant with the
pseudo-control inversion, RK4 at dt = 0.005, the forward-Euler observer, the exact reference
model and the three-channel law (4.10)/(4.18)–(4.20) (49 + 3 + 3 basis functions, the delay
line of 11 + 5 taps holding activated records, the exact "zoh" weight rule), run over a batch
of input uncertainties Λ ~ U[0.6, 1.4]³ (seeded), float64, metrics only (no histories).

Compared, in this one process:
- `benchmarks/_numba_spacecraft.py`: one `numba.njit(parallel=True)` kernel, one run per
  `prange` iteration (scalar loops, fastmath off, nothing allocated per step), on 1 and on 2
  threads (`numba.set_num_threads`). Its constants are read off the jaxmrac system; it stops a
  run where jaxmrac freezes one (same final state and ISE), but does not check jaxmrac's bound
  on the new weights, which a bounded run never approaches;
- `jaxmrac.simulate_batch(make, T, params=Lambdas)` in its default layout (batch-trailing,
  sharded over the host devices that `jaxmrac.configure_cpu` sets up, one per core).

First the Numba kernel is checked against `jaxmrac.simulate` on one run (Λ = (1.2, 0.6, 1.2),
10 s): the largest difference of the attitude history `res.y` must be below 1e-9 (it is at
round-off level). Then each row is timed `--repeat` times (best reported) after a warm-up call:
jaxmrac's warm-up is the full batch, whose extra time over the best call is its compile time;
Numba's warm-up is a small batch (it compiles once, for every size; its compile time is that of
the first call). The table gives ns per run-step (best time / (runs × steps)) and the cores the
best call kept busy (process CPU time / wall time), since this machine's cores may be shared.
The results of the two are compared too (divergence flags, ISE of the bounded runs).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

CHECK_LAMBDA = (1.2, 0.6, 1.2)
CHECK_T = 10.0
CHECK_TOL = 1e-9


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=10000)
    p.add_argument("--t-final", type=float, default=60.0)
    p.add_argument("--repeat", type=int, default=2, help="timed calls per row (best reported)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import jaxmrac

    # XLA reads its flags when its backend starts: this must come before any JAX computation
    flags = jaxmrac.configure_cpu()
    print(f"XLA_FLAGS={flags!r}")
    out = measure(args.runs, args.t_final, args.repeat, seed=args.seed)
    return 0 if out["check_ok"] else 1


def measure(runs=10000, t_final=60.0, repeat=2, *, seed=0, verbose=True) -> dict:
    """The check and the timed rows (see the module docstring) as a dict: ``rows`` (name,
    ``compile_s``, ``wall_s_best``, ``ns_per_run_step``, ``cores_used``, ``cores``),
    ``jaxmrac_over_numba_2_threads`` (jaxmrac's speed-up: Numba's ns over jaxmrac's),
    the trajectory check and the agreement of the two batches."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numba
    import numpy as np

    import jaxmrac as jm

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _numba_spacecraft import simulate_numba

    say = print if verbose else (lambda *a, **k: None)
    N, T = runs, t_final
    sc = jm.scenarios.spacecraft(4)
    n_steps = round(T / sc.dt)
    lams = np.random.default_rng(seed).uniform(0.6, 1.4, size=(N, 3))
    say(f"jax {jax.__version__}, {len(jax.devices())} {jax.devices()[0].platform} devices; "
        f"numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads max; "
        f"{os.cpu_count()} CPUs")  # fmt: skip
    say(f"batch {N} runs x {n_steps} steps (T = {T:g} s, dt = {sc.dt}), float64, noise off\n")

    # ---- compile (a first call of one step), then the trajectory check
    t0 = time.perf_counter()
    simulate_numba(sc, sc.dt, np.ones((1, 3)), history=False)
    numba_compile = time.perf_counter() - t0
    say(f"numba threading layer: {numba.threading_layer()}")
    res = jm.simulate(sc.replace(Lambda=jax.numpy.asarray(CHECK_LAMBDA)), CHECK_T)
    out = simulate_numba(sc, CHECK_T, np.asarray([CHECK_LAMBDA]))
    err = float(np.max(np.abs(out["y0"] - np.asarray(res.y))))
    ise_err = abs(float(out["ise"][0]) - float(res.ise)) / float(res.ise)
    check = dict(check_max_abs_y_diff=err, check_tolerance=CHECK_TOL, check_ok=err <= CHECK_TOL,
                 check_ise_rel_diff=ise_err, runs=N, steps=n_steps, t_final=T)  # fmt: skip
    say(f"trajectory check (one run, Lambda = {CHECK_LAMBDA}, {CHECK_T:g} s): "
        f"max |y_numba - y_jaxmrac| = {err:.3e} (tolerance {CHECK_TOL:g}: "
        f"{'ok' if err <= CHECK_TOL else 'FAILED'}), ISE relative difference "
        f"{ise_err:.1e}\n")  # fmt: skip
    if not err <= CHECK_TOL:
        return check

    def timed(fn, repeat):
        best = None
        for _ in range(repeat):
            c0, t0 = time.process_time(), time.perf_counter()
            r = fn()
            wall = time.perf_counter() - t0
            cpu = time.process_time() - c0
            if best is None or wall < best[0]:
                best = (wall, cpu / wall, r)
        return best

    rows, results = [], {}
    threads_before = numba.get_num_threads()
    for threads in (1, 2):
        numba.set_num_threads(threads)
        simulate_numba(sc, 1.0, lams[: 8 * threads], history=False)  # warm-up: threads up

        def call():
            return simulate_numba(sc, T, lams, history=False)

        wall, busy, r = timed(call, repeat)
        results[threads] = r
        rows.append((f"Numba, {threads} thread{'s' if threads > 1 else ''}", numba_compile,
                     wall, busy, threads))  # fmt: skip
    numba.set_num_threads(threads_before)

    class SetLambda:  # defined once: simulate_batch compiles per make function, as jax.jit
        def __init__(self, system):
            self.system = system

        def __call__(self, lam):
            return self.system.replace(Lambda=lam)

    make = SetLambda(sc)
    lams_j = jax.numpy.asarray(lams)

    def call_jax():
        return jax.block_until_ready(jm.simulate_batch(make, T, params=lams_j).metrics)

    t0 = time.perf_counter()
    call_jax()
    first = time.perf_counter() - t0
    wall, busy, res_b = timed(call_jax, repeat)
    n_dev = len(jax.devices())
    rows.append((f"jaxmrac simulate_batch ({n_dev} devices)", first - wall, wall, busy,
                 min(n_dev, os.cpu_count())))  # fmt: skip

    say(f"  {'':34s} {'compile':>8s} {'best':>9s} {'ns/run-step':>12s} {'cores busy':>11s}")
    ns = {}
    short = []
    for name, comp, wall, busy, cores in rows:
        ns[name] = wall / (N * n_steps) * 1e9
        say(f"  {name:34s} {comp:7.2f}s {wall:8.2f}s {ns[name]:12.1f} {busy:11.2f}")
        if busy < 0.85 * cores:
            short.append(f"{name} kept {busy:.2f} of its {cores} cores busy")
    if short:
        say("  NOTE: " + "; ".join(short) + ": another process was using the CPU?")
    jax_ns, nb2 = ns[rows[-1][0]], ns[rows[1][0]]
    say(f"\n  jaxmrac / Numba on 2 threads, per run-step: {jax_ns / nb2:.2f}x "
        f"(Numba 1 -> 2 threads: {ns[rows[0][0]] / nb2:.2f}x faster)")  # fmt: skip

    # ---- do the two compute the same batch?
    d1, d2 = results[1], results[2]
    same_threads = np.array_equal(d1["ise"], d2["ise"]) and np.array_equal(
        d1["final_state"], d2["final_state"]
    )
    div_n, div_j = d2["diverged"], np.asarray(res_b.diverged)
    ok = ~div_n & ~div_j
    ise_n, ise_j = d2["ise"][ok], np.asarray(res_b.ise)[ok]
    rel = float(np.max(np.abs(ise_n - ise_j) / ise_j)) if ok.any() else float("nan")
    say(f"  Numba 1 and 2 threads bitwise equal: {same_threads}; diverged: Numba "
        f"{int(div_n.sum())}, jaxmrac {int(div_j.sum())} of {N} (same flag in "
        f"{int(np.sum(div_n == div_j))}); ISE of bounded runs, Numba vs jaxmrac: max relative "
        f"difference {rel:.1e}")  # fmt: skip
    return dict(
        check,
        rows=[dict(name=name, compile_s=comp, wall_s_best=wall, cores_used=busy, cores=cores,
                   ns_per_run_step=ns[name]) for name, comp, wall, busy, cores in rows],
        jaxmrac_over_numba_2_threads=nb2 / jax_ns,
        numba_threads_bitwise_equal=bool(same_threads),
        diverged_numba=int(div_n.sum()), diverged_jaxmrac=int(div_j.sum()),
        same_flag=int(np.sum(div_n == div_j)), ise_max_rel_diff=rel,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
