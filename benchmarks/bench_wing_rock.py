"""Benchmark: the wing-rock closed loop (thesis §2.4) through jaxmrac's public API vs plain loops.

Run:  python benchmarks/bench_wing_rock.py [--quick] [--n 8192] [--repeat 5] [--chunk-size 64]

Wing rock with the delay-line adaptive element, 30 s at dt = 0.005 (6000 steps), a batch of N
runs with γ (σ = 0.05/γ), μ and the six b-coefficients sampled per run (seeded), so the runs
differ and a good share of them diverges (flagged and frozen, as in any robustness study).
Timed in one process on this machine:

- `jaxmrac.sim.simulate_batch` in float64 and float32 (chunks of `--chunk-size` runs, sharded
  over the host devices that `jaxmrac.configure_cpu` sets up, one per core), in its default
  batch-trailing layout and, as the baseline of the same run, in ``layout="vmap"``;
- `jaxmrac.simulate` of one run (N = 1), wall time after compilation, with and without histories;
- compile times (first call minus the best later call);
- the same loop in plain NumPy, vectorised over the batch, and in Numba, one run per iteration,
  on 1 and 2 threads (`benchmarks/baselines.py`), after checking that NumPy reproduces jaxmrac's
  trajectory and Numba NumPy's.

Every timing is repeated `--repeat` times; the table gives the best and the median, and the
cores the best call kept busy (CPU time / wall time), because this machine's cores may be
shared with other work. Targets (issue 3): ≤ 30 ns per run-step in float64 and ≤ 15 ns in
float32 at N = 8192, a single run < 1 ms, compile < 5 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jaxmrac as jm

# `baselines` lives next to this file (also when this module is imported by `python -m benchmarks`)
if os.path.dirname(os.path.abspath(__file__)) not in sys.path:
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

T_FINAL = 30.0
NUMPY_BATCH = "NumPy loop, vectorised over N"
NUMPY_SINGLE = "NumPy loop, N = 1"
NUMBA_1 = "Numba loop, 1 thread"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 1024, 3 repeats (a smoke run)")
    ap.add_argument("--n", type=int, default=8192, help="batch size (default 8192)")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per row (default 5)")
    ap.add_argument("--chunk-size", type=int, default=None, help="default: simulate_batch's")
    ap.add_argument("--devices", type=int, default=None, help="host devices (default: cores)")
    ap.add_argument("--no-baselines", action="store_true", help="skip NumPy and Numba")
    args = ap.parse_args()
    if args.quick:
        args.n, args.repeat = min(args.n, 1024), min(args.repeat, 3)

    # XLA reads its flags when its backend starts: this must come before any JAX computation.
    flags = jm.configure_cpu(n_devices=args.devices)

    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from baselines import loop_args

    n, n_steps = args.n, round(T_FINAL / 0.005)
    base = jm.scenarios.wing_rock(mu=85.0)
    params = sample_params(base, n, seed=0)
    rows, notes = [], []
    print(f"XLA_FLAGS={flags}")
    print(
        f"{len(jax.devices())} devices, {os.cpu_count()} cores; N = {n}, chunk {args.chunk_size or 'default'}"
    )

    # ---- jaxmrac, batched, float64 and float32
    results = {}
    for layout in ("trailing", "vmap"):
        for name, dtype in (("float64", jnp.float64), ("float32", jnp.float32)):
            first, runs, res = time_batch(
                base, params, dtype, layout=layout, chunk_size=args.chunk_size, repeat=args.repeat
            )
            label = f"jaxmrac simulate_batch, {name}" + ("" if layout == "trailing" else ", vmap")
            rows.append((label, runs, n * n_steps, "batch"))
            compile_s = first - min(r[0] for r in runs)
            notes.append(f"compile, simulate_batch {name} ({layout} layout): {compile_s:.2f} s")
            if layout == "trailing":
                results[name] = res
            else:
                ref = results[name]
                same = np.mean(np.asarray(res.diverged) == np.asarray(ref.diverged))
                ok = ~np.asarray(res.diverged) & ~np.asarray(ref.diverged)
                ise_v, ise_t = np.asarray(res.ise)[ok], np.asarray(ref.ise)[ok]
                d = np.max(np.abs(ise_v - ise_t) / ise_t)
                notes.append(
                    f"{name}: vmap layout vs trailing (sums in another order): same divergence "
                    f"flag in {100 * same:.2f} % of runs, ISE of bounded runs within {d:.1e} "
                    f"(relative)"
                )
    div = np.asarray(results["float64"].diverged)
    div32 = np.asarray(results["float32"].diverged)
    both = ~div & ~div32
    ise64, ise32 = np.asarray(results["float64"].ise), np.asarray(results["float32"].ise)
    notes.append(f"diverged (float64): {int(div.sum())} of {n} runs ({100 * div.mean():.0f} %)")
    notes.append(
        f"float32 vs float64: same divergence flag in {100 * np.mean(div == div32):.2f} % of "
        f"runs; ISE of bounded runs within {np.max(np.abs(ise32 - ise64)[both] / ise64[both]):.1e} "
        f"(relative)"
    )

    # ---- jaxmrac, one run
    for save in (True, False):
        first, runs = time_single(base, save, max(4 * args.repeat, 20))
        rows.append((f"jaxmrac simulate, N = 1, save={save}", runs, n_steps, "single"))
        notes.append(f"compile, simulate save={save}: {first - min(r[0] for r in runs):.2f} s")

    # ---- baselines
    if not args.no_baselines:
        kw = loop_args(base, **{k: np.asarray(v) for k, v in params.items()})
        reps = max(1, min(args.repeat, 3))  # a NumPy or Numba call at N = 8192 takes seconds
        phi_chk = check_numpy(base, params, kw, min(n, 256), n_steps, notes)
        rows.append((NUMPY_BATCH, time_numpy(kw, n_steps, reps), n * n_steps, "batch"))
        # at N = 1 the NumPy loop is all interpreter overhead: 500 steps show it
        rows.append((NUMPY_SINGLE, time_numpy(_take(kw, 1), 500, reps), 500, "single"))
        try:
            import numba  # noqa: F401
        except ImportError:
            notes.append("numba is not installed: Numba baselines skipped")
        else:
            for threads in (1, 2):
                run, _ = numba_loop(threads, kw)
                if threads == 1:
                    with np.errstate(all="ignore"):
                        check_numba(run, kw, phi_chk, n_steps, notes)
                runs = time_numba(run, kw, n_steps, threads, reps)
                name = NUMBA_1 if threads == 1 else f"Numba loop, {threads} threads (prange)"
                rows.append((name, runs, n * n_steps, "batch"))

    print_table(rows, n, n_steps)
    for note in notes:
        print("  " + note)
    print_targets(rows)


def time_batch(
    base, params, dtype, *, layout="trailing", chunk_size=None, repeat=5, t_final=T_FINAL
):
    """`jaxmrac.sim.simulate_batch` of the runs `params` (NumPy arrays, `sample_params`) in
    `dtype`: (wall s of the first call, [(wall s, CPU s)] of `repeat` more calls, the result).
    The first call compiles (a new `Make`, so a new program): its extra time is the compile
    time."""
    import jax.numpy as jnp

    make = Make(jm.sim.astype(base, dtype))
    p = {k: jnp.asarray(v, dtype) for k, v in params.items()}

    def call():
        return jm.sim.simulate_batch(make, t_final, params=p, chunk_size=chunk_size, layout=layout)

    first, _, res = timed(call)
    runs = [timed(call)[:2] for _ in range(repeat)]
    return first, runs, res


def time_single(base, save, repeat, t_final=T_FINAL):
    """`jaxmrac.simulate` of one run: (wall s of the first call, [(wall s, CPU s)] of `repeat`
    more)."""

    def one():
        return jm.simulate(base, t_final, save=save)

    first, _, _ = timed(one)
    return first, [timed(one)[:2] for _ in range(repeat)]


def time_numpy(kw, n_steps, repeat):
    """The vectorised NumPy loop (`baselines.numpy_wing_rock`) over the runs of `kw`:
    [(wall s, CPU s)] of `repeat` calls."""
    import numpy as np
    from baselines import numpy_wing_rock

    with np.errstate(all="ignore"):  # diverging runs overflow in the plain loops
        return [timed(lambda: numpy_wing_rock(n_steps, **kw))[:2] for _ in range(repeat)]


def numba_loop(threads, kw):
    """The Numba loop (`baselines.numba_wing_rock`) for `threads` threads (1: no prange),
    compiled on a short call: (run, compile wall s)."""
    import numpy as np
    from baselines import numba_wing_rock

    run = numba_wing_rock(parallel=threads > 1)
    _numba_threads(threads)
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        run(*_numba_args(10, _take(kw, 1)))
    return run, time.perf_counter() - t0


def time_numba(run, kw, n_steps, threads, repeat):
    """[(wall s, CPU s)] of `repeat` calls of a `numba_loop` over the runs of `kw`."""
    import numpy as np

    _numba_threads(threads)
    full = _numba_args(n_steps, kw)
    with np.errstate(all="ignore"):
        return [timed(lambda: run(*full))[:2] for _ in range(repeat)]


def _numba_threads(threads):
    import numba

    if threads > 1:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))


class Make:
    """params -> ClosedLoop for one run: γ, σ, μ and b vary, the rest is `system`'s."""

    def __init__(self, system):
        self.system = system

    def __call__(self, p):
        import equinox as eqx

        s = self.system
        s = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, s, p["gamma"])
        s = eqx.tree_at(lambda s: s.adaptive.channels[0].sigma, s, p["sigma"])
        s = eqx.tree_at(lambda s: s.adaptive.mu, s, p["mu"])
        return eqx.tree_at(lambda s: s.plant.b, s, p["b"])


def sample_params(system, n, seed):
    """γ log-uniform in [700, 1400] with σ = 0.05/γ (§2.4), μ uniform in [75, 87]
    (μ̄ = 87.59), each b-coefficient scaled by U[0.8, 1.2]."""
    import numpy as np

    rng = np.random.default_rng(seed)
    gamma = np.exp(rng.uniform(np.log(700.0), np.log(1400.0), n))
    return dict(
        gamma=gamma,
        sigma=0.05 / gamma,
        mu=rng.uniform(75.0, 87.0, n),
        b=np.asarray(system.plant.b)[None, :] * rng.uniform(0.8, 1.2, (n, 6)),
    )


def check_numpy(base, params, kw, n_chk, n_steps, notes):
    """NumPy loop vs jaxmrac on the first `n_chk` runs, φ_k and u_k; returns NumPy's φ."""
    import numpy as np
    from baselines import numpy_wing_rock

    sub = {k: v[:n_chk] for k, v in params.items()}
    res = jm.sim.simulate_batch(Make(base), T_FINAL, params=sub, save=True)
    with np.errstate(all="ignore"):
        phi, u, _ = numpy_wing_rock(n_steps, **_take(kw, n_chk))
    y, uj, t = np.asarray(res.y[:, :, 0]), np.asarray(res.u[:, :, 0]), np.asarray(res.t[0])
    bounded = ~np.asarray(res.diverged)
    # a diverging run is compared until 1 s before it was flagged: near the divergence bound
    # rounding differences are amplified (jaxmrac then freezes it; NumPy runs on to inf)
    before = t[None, :] < np.asarray(res.t_diverged)[:, None] - 1.0
    e_b = max(np.max(np.abs(y - phi.T)[bounded]), np.max(np.abs(uj - u.T)[bounded]))
    e_d = np.max(np.abs(y - phi.T)[~bounded][before[~bounded]], initial=0.0)
    notes.append(
        f"trajectory check on {n_chk} runs, NumPy loop vs jaxmrac: max |Δφ|, |Δu| = {e_b:.1e} on "
        f"the {int(bounded.sum())} bounded runs (whole 30 s); max |Δφ| = {e_d:.1e} on the "
        f"diverging ones until 1 s before they were flagged"
    )
    return phi, bounded


def check_numba(run, kw, phi_chk, n_steps, notes):
    """Numba's final φ after n_steps - 1 steps is NumPy's φ at the last sample."""
    import numpy as np

    phi, bounded = phi_chk
    m = phi.shape[1]
    kw_m = _take(kw, m)
    out = run(*_numba_args(n_steps - 1, kw_m))
    err = np.max(np.abs(out - phi[-1])[bounded])
    notes.append(f"Numba vs NumPy loop, φ at 30 s on the same {int(bounded.sum())} runs: {err:.1e}")


def _numba_args(n_steps, kw):
    return (
        n_steps, kw["Kx"][0], kw["Kx"][1], kw["Kr"], kw["L"][0], kw["L"][1], kw["r0"],
        kw["gamma"], kw["sigma"], kw["mu"], kw["b"], kw["a"], kw["scale"], kw["D"], kw["dt"],
    )  # fmt: skip


def _take(kw, m):
    per_run = ("gamma", "sigma", "mu", "b")
    return {k: (v[:m] if k in per_run else v) for k, v in kw.items()}


def timed(fn):
    """(wall s, process CPU s, result) of one call."""
    import jax

    t0, c0 = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(fn())
    return time.perf_counter() - t0, time.process_time() - c0, out


def print_table(rows, n, n_steps):
    """rows: (name, [(wall, cpu), ...], run-steps per call, "batch" | "single")."""
    best = {name: min(w for w, _ in runs) / steps for name, runs, steps, _ in rows}
    numpy = {"batch": best.get(NUMPY_BATCH), "single": best.get(NUMPY_SINGLE)}
    numba = best.get(NUMBA_1)
    print()
    print(f"wing rock, {T_FINAL:g} s at dt = 0.005 ({n_steps} steps); batch rows N = {n}")
    print(
        f"{'':38s} {'ns per run-step':>17s} {'wall per call':>17s} {'cores':>6s}"
        f" {'speed-up vs':>17s}"
    )
    print(
        f"{'':38s} {'best':>8s} {'median':>8s} {'best':>8s} {'median':>8s} {'used':>6s}"
        f" {'NumPy':>8s} {'Numba-1':>8s}"
    )
    print("-" * 106)
    for name, runs, steps, kind in rows:
        walls = [w for w, _ in runs]
        b, m = min(walls), statistics.median(walls)
        cores = min(runs)[1] / b
        per = b / steps
        ratio = lambda ref, per=per: f"{ref / per:8.1f}" if ref else f"{'-':>8s}"
        print(
            f"{name:38s} {1e9 * b / steps:8.1f} {1e9 * m / steps:8.1f} {_fmt_s(b)} {_fmt_s(m)}"
            f" {cores:6.2f} {ratio(numpy[kind])} {ratio(numba)}"
        )
    print(
        "speed-up = the baseline's best time per run-step / this row's (N = 1 rows against NumPy\n"
        "at N = 1); cores used = CPU time / wall time of the best call."
    )


def print_targets(rows):
    best = {name: min(w for w, _ in runs) / steps for name, runs, steps, _ in rows}
    checks = [
        ("float64 batch ≤ 30 ns/run-step", best["jaxmrac simulate_batch, float64"] * 1e9, 30.0),
        ("float32 batch ≤ 15 ns/run-step", best["jaxmrac simulate_batch, float32"] * 1e9, 15.0),
        ("single run < 1 ms", best["jaxmrac simulate, N = 1, save=True"] * 6000e3, 1.0),
    ]
    print("targets (issue 3), best of repeats:")
    for label, value, limit in checks:
        print(f"  {label:32s} {value:8.2f}  {'met' if value <= limit else 'NOT met'}")


def _fmt_s(t):
    return f"{t:7.3f}s" if t >= 0.1 else f"{1e3 * t:6.2f}ms"


if __name__ == "__main__":
    main()
