"""Benchmark: Monte Carlo studies of the wing rock through `jaxmrac.montecarlo.run` with the store on.

    python benchmarks/bench_montecarlo.py [--runs 1000 10000 100000] [--t-final 30] [--chunk 16384]
                                          [--processes]

The §2.4 wing rock (μ = 85, delay-line law), 30 s at dt = 0.005 s (6000 steps), float64,
d0 ~ U[0.7, 1.3] and γ ~ logU[200, 2000] sampled, results written chunk by chunk to a zarr
store in a temporary folder. For each size: the wall time of the first study of the process
(compilation included) and of a second one (compiled code reused: what a warm persistent
compilation cache gives a new process, minus its ~1.5 s of imports), runs/s, ns per run-step,
and the process's peak resident memory so far. With `--processes`, the largest size again in
two new processes that share new caches, those `jaxmrac montecarlo` turns on (the persistent
compilation cache, `enable_compilation_cache`, and the traced programs, `jaxmrac._programs`):
the first fills them, the second is what a rerun of the command gets; each row gives the
study's wall time and the whole process' (interpreter start, imports).

The issue's targets (10⁵ runs × 30 s): at most 12 s wall including compilation and writing, at
most 8 s warm, memory under 2 GiB.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, nargs="+", default=[1000, 10000, 100000])
    p.add_argument("--t-final", type=float, default=30.0)
    p.add_argument("--chunk", type=int, default=None, help="default: montecarlo's")
    p.add_argument("--processes", action="store_true",
                   help="also the largest size in two new processes sharing new caches")  # fmt: skip
    p.add_argument("--child", metavar="CACHE", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    import jaxmrac

    jaxmrac.configure_cpu()
    import jax

    jax.config.update("jax_enable_x64", True)
    if args.child:  # (one study in this new process, its row printed as JSON)
        from jaxmrac.cli import _caches  # the caches `jaxmrac montecarlo` turns on, as it does

        os.environ["JAXMRAC_CACHE_DIR"] = args.child
        os.environ.pop("JAXMRAC_NO_CACHE", None)
        with _caches(no_cache=False):
            (row,) = measure(args.runs[:1], t_final=args.t_final, chunk=args.chunk,
                             verbose=False, calls=("new process",))  # fmt: skip
        print(json.dumps(row))
        return 0
    measure(args.runs, t_final=args.t_final, chunk=args.chunk)
    if args.processes:
        measure_processes(max(args.runs), t_final=args.t_final, chunk=args.chunk)
    return 0


def measure_processes(n=100000, *, t_final=30.0, chunk=None, verbose=True):
    """The study of `n` runs in two new processes, one after the other, sharing new caches
    (those of `jaxmrac montecarlo`): rows as `measure`'s, `call` "new process, empty cache" and
    "new process, warm cache", with `process_s`, the whole process' wall time."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for call in ("new process, empty cache", "new process, warm cache"):
            cmd = [sys.executable, os.path.abspath(__file__), "--child", cache, "--runs", str(n),
                   "--t-final", str(t_final)] + (["--chunk", str(chunk)] if chunk else [])  # fmt: skip
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True, check=True)
            row = json.loads(done.stdout.splitlines()[-1])
            row.update(call=call, process_s=time.perf_counter() - t0)
            rows.append(row)
            if verbose:
                print(f"  {n:8d} {call}: the study {row['wall_s']:.2f} s, the process "
                      f"{row['process_s']:.2f} s, peak RSS {row['peak_rss_gib']:.2f}G")  # fmt: skip
    return rows


def peak_rss_gib():
    """The process's peak resident set size so far, GiB (`ru_maxrss`: KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def measure(runs=(1000, 10000, 100000), *, t_final=30.0, chunk=None, verbose=True,
            calls=("first", "second")):  # fmt: skip
    """For each size in `runs`, a first and a second study (store on, in a temporary folder):
    one dict per study (wall s, runs/s, ns per run-step, the process's peak RSS so far in GiB,
    the fraction of runs stopped), printed as a table row as it is measured when `verbose`."""
    import jax

    import jaxmrac as jm
    from jaxmrac import montecarlo as mc

    wr = jm.scenarios.wing_rock(mu=85.0)
    samples = {"d0": mc.uniform(0.7, 1.3), "gamma": mc.loguniform(200.0, 2000.0)}
    steps = round(t_final / wr.dt)
    if verbose:
        print(f"jax {jax.__version__}, {len(jax.devices())} devices, {os.cpu_count()} CPUs; "
              f"T = {t_final:g} s ({steps} steps), float64, store on, chunk "
              f"{chunk or 'default'}\n")  # fmt: skip
        print(f"  {'runs':>8s} {'call':6s} {'wall':>8s} {'runs/s':>10s} {'ns/run-step':>12s} "
              f"{'peak RSS':>9s}  stopped")  # fmt: skip
    rows = []
    for n in runs:
        for call in calls:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                study = mc.run(wr, samples, t_final, n=n, seed=0, store=os.path.join(d, "s"),
                               chunk_size=chunk, progress=False)  # fmt: skip
                wall = time.perf_counter() - t0
            rss = peak_rss_gib()
            stopped = float((~study.bounded).mean())
            rows.append(dict(runs=n, call=call, steps=steps, t_final_s=t_final, wall_s=wall,
                             runs_per_s=n / wall, ns_per_run_step=wall / (n * steps) * 1e9,
                             peak_rss_gib=rss, stopped_fraction=stopped))  # fmt: skip
            if verbose:
                print(f"  {n:8d} {call:6s} {wall:7.2f}s {n / wall:10.0f} "
                      f"{wall / (n * steps) * 1e9:12.2f} {rss:8.2f}G  {stopped:.1%}")  # fmt: skip
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
