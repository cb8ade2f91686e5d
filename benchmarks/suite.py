"""`python -m benchmarks`: a curated set of jaxmrac's benchmarks in one run, a table and a JSON file.

    python -m benchmarks [--quick] [--json PATH] [--skip SECTION ...]
    python -m benchmarks --readme [--from PATH] [--readme-file README.md]

The measurements are the bench scripts' own functions (`bench_wing_rock.time_batch`, ...,
`bench_spacecraft.measure`, `bench_uav.measure`, `bench_montecarlo.measure`,
`bench_tuning.gradient_ratios`, `bench_mu_bar.make_system`, `bench_startup.main`) and
`baselines.py`'s NumPy and Numba loops, all in this one process (the start-up section runs
fresh processes of its own). In this order:

- montecarlo: `jaxmrac.montecarlo.run` on the wing rock with the store on, a first study
  (compilation included) and a second one; runs per second (first here, so that its peak memory
  is the study's own);
- wing_rock: `simulate_batch` of the wing rock, 30 s at dt = 0.005, N in {1, 64, 1024, 8192}
  sampled runs, float64 and float32; `simulate` of one run; compile times;
- spacecraft: the Chapter 4 spacecraft with noise against the wing rock, same batch and horizon;
- uav: the Chapter 5 UAV surrogate (45 states, 900 weights);
- mu_bar: `jaxmrac.design.mu_bar` on a random 45-state system;
- gradient: the time of a gradient over that of the forward pass of the same 64-run batch;
- baselines: the same wing-rock runs in the vectorised NumPy loop and in the Numba loop on 1 and
  2 threads (float64), after checking that they compute jaxmrac's trajectories (last: the NumPy
  loop's histories take gigabytes at N = 8192, which would hide jaxmrac's memory);
- spacecraft_numba: the Chapter 4 spacecraft (noise off) against a Numba loop of the same
  closed loop on 1 and 2 threads (`bench_spacecraft_numba.measure`, after its trajectory check);
- startup (full run only): import and first-run times in fresh processes, with and without the
  persistent compilation cache.

The JSON holds plain numbers with their unit in the key (``ns_per_run_step``, ``compile_s``,
``peak_rss_mib``) and the machine. Peak memory is the process's peak resident set size
(``resource.getrusage``'s ``ru_maxrss``): tracemalloc sees only Python's allocations, not XLA's
buffers and compiled code. It only grows, so each section's value includes those before it.
Nothing here is asserted: timings on a shared machine vary; the JSON says how busy each timed
call kept the cores (``cores_used``).

`--readme` writes the tables of a results file into README.md, between the markers
``<!-- perf-table:start -->`` and ``<!-- perf-table:end -->``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import statistics
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_JSON = HERE / "results" / "bench.json"
README = ROOT / "README.md"
START, END = "<!-- perf-table:start -->", "<!-- perf-table:end -->"
SCHEMA = "jaxmrac-bench/1"
WING_ROCK_N = (1, 64, 1024, 8192)
BASELINES = ("numpy", "numba_1_thread", "numba_2_threads")
LABELS = {
    ("jaxmrac", "float64"): "jaxmrac `simulate_batch`, float64",
    ("jaxmrac", "float32"): "jaxmrac `simulate_batch`, float32",
    ("jaxmrac_simulate", "float64"): "jaxmrac `simulate`, one run, no histories (float64)",
    ("numpy", "float64"): "NumPy loop, vectorised over N (float64)",
    ("numba_1_thread", "float64"): "Numba loop, 1 thread (float64)",
    ("numba_2_threads", "float64"): "Numba loop, 2 threads (float64)",
}
SHORT = {"numpy": "NumPy loop", "numba_1_thread": "Numba loop, 1 thread",
         "numba_2_threads": "Numba loop, 2 threads"}  # fmt: skip
RSS_METHOD = (
    "resource.getrusage(RUSAGE_SELF).ru_maxrss: the process's peak resident set size so far "
    "(XLA's buffers and compiled code included, which tracemalloc does not see); it only grows, "
    "so each section's value includes the sections before it"
)


@dataclass(frozen=True)
class Plan:
    """What one run measures: `quick` (a few minutes on 2 cores) or the full set."""

    quick: bool
    repeat: int  # timed jaxmrac calls per wing-rock row (4x at N <= 64)
    single_repeat: int  # timed calls of one `simulate` run
    baseline_repeat: int  # timed calls per NumPy / Numba row
    spacecraft_runs: int
    spacecraft_t_final: float
    spacecraft_repeat: int
    uav_runs: tuple
    uav_t_final: float
    uav_repeat: int
    montecarlo_runs: tuple
    mu_bar_repeat: int
    spacecraft_numba: tuple  # (runs, t_final, repeat) of the Ch. 4 spacecraft against Numba
    wing_rock_n: tuple = WING_ROCK_N


PLANS = {
    "quick": Plan(True, repeat=3, single_repeat=20, baseline_repeat=1, spacecraft_runs=128,
                  spacecraft_t_final=20.0, spacecraft_repeat=3, uav_runs=(64,), uav_t_final=10.0,
                  uav_repeat=2, montecarlo_runs=(10_000,), mu_bar_repeat=3,
                  spacecraft_numba=(1000, 20.0, 1)),
    "full": Plan(False, repeat=5, single_repeat=50, baseline_repeat=3, spacecraft_runs=256,
                 spacecraft_t_final=60.0, spacecraft_repeat=10, uav_runs=(64, 256),
                 uav_t_final=10.0, uav_repeat=3, montecarlo_runs=(100_000,), mu_bar_repeat=5,
                 spacecraft_numba=(10_000, 60.0, 2)),
}  # fmt: skip


# ---------------------------------------------------------------------------- the sections
# each: (plan, ctx, results) -> the section's dict (or None when it filled `results` itself)


def _timing(calls, run_steps, **fields):
    """A row from [(wall s, CPU s)] of repeated calls, each of `run_steps` run-steps."""
    walls = [w for w, _ in calls]
    best, med = min(walls), statistics.median(walls)
    cores = min(calls)[1] / best
    return dict(fields, ns_per_run_step=best / run_steps * 1e9,
                ns_per_run_step_median=med / run_steps * 1e9, wall_s_best=best, wall_s_median=med,
                cores_used=cores, repeats=len(calls))  # fmt: skip


def _wing_rock_inputs(ctx):
    """The wing rock (μ = 85) and `bench_wing_rock.sample_params` of max(N) runs (seed 0); a
    batch of N takes the first N, so every implementation runs the same runs."""
    if "wing_rock_inputs" not in ctx:
        import jaxmrac as jm

        from . import bench_wing_rock as bwr

        base = jm.scenarios.wing_rock(mu=85.0)
        ctx["wing_rock_inputs"] = base, bwr.sample_params(base, max(WING_ROCK_N), seed=0)
    return ctx["wing_rock_inputs"]


def _wing_rock_header(base):
    from . import bench_wing_rock as bwr

    steps = round(bwr.T_FINAL / base.dt)
    return dict(t_final_s=bwr.T_FINAL, dt_s=float(base.dt), steps=steps,
                sample="bench_wing_rock.sample_params, seed 0: gamma log-uniform in [700, 1400], "
                "sigma = 0.05/gamma, mu uniform in [75, 87], each b scaled by U[0.8, 1.2]; a "
                f"batch of N is the first N of {max(WING_ROCK_N)} runs", batches=[],
                single_run=[], checks=[])  # fmt: skip


def section_wing_rock(plan, ctx, results):
    import jax.numpy as jnp
    import numpy as np

    from . import bench_wing_rock as bwr

    base, params = _wing_rock_inputs(ctx)
    out = results.setdefault("wing_rock", _wing_rock_header(base))
    steps = out["steps"]
    for n in plan.wing_rock_n:
        sub = {k: v[:n] for k, v in params.items()}
        rep = plan.repeat * (4 if n <= 64 else 1)
        for dtype in ("float64", "float32"):
            first, runs, res = bwr.time_batch(base, sub, getattr(jnp, dtype), repeat=rep)
            row = _timing(runs, n * steps, runs=n, implementation="jaxmrac", dtype=dtype,
                          compile_s=first - min(w for w, _ in runs),
                          diverged_fraction=float(np.mean(np.asarray(res.diverged))))  # fmt: skip
            out["batches"].append(row)
            print(f"  jaxmrac N = {n:5d} {dtype}: {row['ns_per_run_step']:9.1f} ns per run-step "
                  f"(compile {row['compile_s']:.2f} s)", flush=True)  # fmt: skip
    for save in (True, False):
        first, runs = bwr.time_single(base, save, plan.single_repeat)
        walls = [w for w, _ in runs]
        out["single_run"].append(dict(
            save=save, ms_per_run_best=1e3 * min(walls),
            ms_per_run_median=1e3 * statistics.median(walls),
            compile_s=first - min(walls), repeats=len(walls)))  # fmt: skip
        print(f"  jaxmrac simulate, one run, save={save}: {1e3 * min(walls):.3f} ms", flush=True)
        if not save:  # the N = 1 column's natural call (simulate_batch pads a batch to a chunk)
            out["batches"].append(_timing(runs, steps, runs=1, implementation="jaxmrac_simulate",
                                          dtype="float64"))  # fmt: skip
    return None


def section_baselines(plan, ctx, results):
    import numpy as np

    from . import bench_wing_rock as bwr
    from .baselines import loop_args

    base, params = _wing_rock_inputs(ctx)
    out = results.setdefault("wing_rock", _wing_rock_header(base))
    steps = out["steps"]
    kw_all = loop_args(base, **{k: np.asarray(v) for k, v in params.items()})
    reps = plan.baseline_repeat
    n_chk = min(256, max(plan.wing_rock_n))
    phi_chk = bwr.check_numpy(base, {k: v[:n_chk] for k, v in params.items()},
                              bwr._take(kw_all, n_chk), n_chk, steps, out["checks"])  # fmt: skip
    for n in plan.wing_rock_n:
        runs = bwr.time_numpy(bwr._take(kw_all, n), steps, reps)
        out["batches"].append(_timing(runs, n * steps, runs=n, implementation="numpy",
                                      dtype="float64"))  # fmt: skip
        print(f"  NumPy N = {n:5d}: {out['batches'][-1]['ns_per_run_step']:9.1f} ns", flush=True)
    try:
        import numba  # noqa: F401
    except ImportError:
        out["checks"].append("numba is not installed: Numba baselines skipped")
        return None
    for threads in (1, 2):
        run, compile_s = bwr.numba_loop(threads, kw_all)
        name = "numba_1_thread" if threads == 1 else f"numba_{threads}_threads"
        out[f"{name}_compile_s"] = compile_s
        if threads == 1:
            with np.errstate(all="ignore"):
                bwr.check_numba(run, bwr._take(kw_all, n_chk), phi_chk, steps, out["checks"])
        for n in plan.wing_rock_n:
            runs = bwr.time_numba(run, bwr._take(kw_all, n), steps, threads, reps)
            out["batches"].append(_timing(runs, n * steps, runs=n, implementation=name,
                                          dtype="float64"))  # fmt: skip
            print(f"  Numba {threads} thread(s) N = {n:5d}: "
                  f"{out['batches'][-1]['ns_per_run_step']:9.1f} ns", flush=True)  # fmt: skip
    for note in out["checks"]:
        print("  " + note)
    return None


def section_spacecraft_numba(plan, ctx, results):
    try:
        import numba  # noqa: F401
    except ImportError:
        return dict(skipped="numba is not installed")
    from . import bench_spacecraft_numba

    runs, t_final, repeat = plan.spacecraft_numba
    out = bench_spacecraft_numba.measure(runs, t_final, repeat)
    if not out["check_ok"]:
        raise RuntimeError(f"the Numba spacecraft loop differs from jaxmrac by "
                           f"{out['check_max_abs_y_diff']:.3g} on the attitude history of one "
                           "10 s run (tolerance 1e-9)")  # fmt: skip
    return dict(system="jm.scenarios.spacecraft(4), noise off, Lambda ~ U[0.6, 1.4]^3 per run; "
                "benchmarks/_numba_spacecraft.py on 1 and 2 threads", **out)  # fmt: skip


def section_spacecraft(plan, ctx, results):
    from . import bench_spacecraft

    rows = bench_spacecraft.measure((("wing rock", "trailing"), ("spacecraft", "trailing")),
                                    runs=plan.spacecraft_runs, t_final=plan.spacecraft_t_final,
                                    repeat=plan.spacecraft_repeat)  # fmt: skip
    ns = {r["system"]: r["ns_per_run_step"] for r in rows}
    return dict(system="jm.scenarios.spacecraft(4, noise=True), Lambda ~ U[0.6, 1.4]^3 per run, "
                "one noise key per run; against the wing rock with its b scaled by U[0.8, 1.2]",
                rows=rows, spacecraft_over_wing_rock=ns["spacecraft"] / ns["wing rock"])  # fmt: skip


def section_uav(plan, ctx, results):
    from . import bench_uav

    rows = bench_uav.measure(plan.uav_runs, t_final=plan.uav_t_final, repeat=plan.uav_repeat,
                             layouts=("trailing",), systems=("UAV 45-sur.",))  # fmt: skip
    return dict(system='jm.scenarios.flexible_uav("45-surrogate"), coupling k ~ U[0, 0.01] per '
                "run", rows=rows)  # fmt: skip


def section_montecarlo(plan, ctx, results):
    from . import bench_montecarlo

    rows = bench_montecarlo.measure(plan.montecarlo_runs, t_final=30.0)
    rows += bench_montecarlo.measure_processes(max(plan.montecarlo_runs), t_final=30.0)
    return dict(study="jm.montecarlo.run(wing_rock(mu=85), d0 ~ U[0.7, 1.3], gamma ~ "
                "logU[200, 2000], 30 s, store on); 'first' includes compilation; 'new "
                "process, ...': the largest study alone in two new processes that share a new "
                "persistent compilation cache", rows=rows)  # fmt: skip


def section_mu_bar(plan, ctx, results):
    from jaxmrac.design import mu_bar

    from .bench_mu_bar import make_system

    Ae, B, C, Q0 = make_system(45, 3, 0)
    times = []
    for _ in range(plan.mu_bar_repeat):
        t0 = time.perf_counter()
        value = mu_bar(Ae, B, C, Q0)
        times.append(time.perf_counter() - t0)
    print(f"  mu_bar = {value:.6g}, best {1e3 * min(times):.1f} ms")
    return dict(states=45, inputs=3, seed=0, mu_bar=float(value), ms_per_call_best=1e3 * min(times),
                ms_per_call_median=1e3 * statistics.median(times), repeats=len(times))  # fmt: skip


def section_gradient(plan, ctx, results):
    bench_tuning = ctx.get("bench_tuning")
    if bench_tuning is None:
        from . import bench_tuning  # (configures XLA: imported before JAX starts, see main)
    elif isinstance(bench_tuning, BaseException):
        raise bench_tuning
    rows = [dict(case=r["case"], mode=r["mode"], layout=r["layout"], runs=r["runs"],
                 steps=r["steps"], forward_ms=1e3 * r["forward_s"],
                 gradient_ms=1e3 * r["gradient_s"], gradient_over_forward=r["ratio"],
                 compile_gradient_s=r["compile_gradient_s"])
            for r in bench_tuning.gradient_ratios(plan.quick)]  # fmt: skip
    return dict(what="bench_tuning.gradient_ratios: value and gradient in (gamma, mu) of a 64-run "
                f"batch over the forward pass of the same batch (quick={plan.quick})", rows=rows)  # fmt: skip


def section_startup(plan, ctx, results):
    from . import bench_startup

    # fresh processes, as a user starts them: without the flags this process set for itself
    flags = os.environ.get("XLA_FLAGS")
    _set_env("XLA_FLAGS", ctx.get("xla_flags_before"))
    try:
        return bench_startup.main([])
    finally:
        _set_env("XLA_FLAGS", flags)


def _set_env(name, value):
    if value is None:
        os.environ.pop(name, None)
    else:
        os.environ[name] = value


SECTIONS = (
    ("montecarlo", section_montecarlo),
    ("wing_rock", section_wing_rock),
    ("spacecraft", section_spacecraft),
    ("uav", section_uav),
    ("mu_bar", section_mu_bar),
    ("gradient", section_gradient),
    ("baselines", section_baselines),
    ("spacecraft_numba", section_spacecraft_numba),
    ("startup", section_startup),  # full run only
)
JAXMRAC_SECTIONS = ("montecarlo", "wing_rock", "spacecraft", "uav", "mu_bar", "gradient")


def sections_for(plan, skip=()):
    return [(n, f) for n, f in SECTIONS
            if n not in skip and not (plan.quick and n == "startup")]  # fmt: skip


# ---------------------------------------------------------------------------- the run


def peak_rss_mib():
    """The process's peak resident set size so far, MiB (Linux reports ru_maxrss in KiB)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 2**10


def machine_info():
    import jax

    def version(module):
        try:
            return __import__(module).__version__
        except ImportError:
            return None

    cpu = platform.processor() or None
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")),
                       cpu)  # fmt: skip
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    rev = None
    try:
        import subprocess

        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10).stdout.strip() or None  # fmt: skip
    except (OSError, ValueError, subprocess.SubprocessError):
        pass
    devices = jax.devices()
    return dict(cpu_count=os.cpu_count(), cpus_usable=usable, cpu_model=cpu,
                platform=platform.platform(), python=platform.python_version(),
                jax=jax.__version__, jaxlib=version("jaxlib"), numpy=version("numpy"),
                numba=version("numba"), backend=jax.default_backend(), device_count=len(devices),
                devices=[str(d) for d in devices], x64=bool(jax.config.jax_enable_x64),
                xla_flags=os.environ.get("XLA_FLAGS", ""), git_revision=rev,
                load_average_1min_start=_load())  # fmt: skip


def _load():
    """The 1-minute load average (other work on the machine, and this run's own)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def run(plan, sections, *, ctx=None, log=print):
    """Run `sections` ((name, function) pairs) under `plan`: the results dict. A section that
    fails is recorded under ``errors`` (with its traceback on stderr) and the others still run."""
    t_start = time.perf_counter()
    results = dict(schema=SCHEMA, mode="quick" if plan.quick else "full",
                   date_utc=datetime.datetime.now(datetime.timezone.utc).isoformat(
                       timespec="seconds"), revision=git_revision(), machine=machine_info(),
                   memory=dict(method=RSS_METHOD, peak_rss_mib_after={}), section_wall_s={},
                   errors={})  # fmt: skip
    ctx = {} if ctx is None else ctx
    for name, fn in sections:
        log(f"\n== {name}", flush=True)
        t0 = time.perf_counter()
        try:
            out = fn(plan, ctx, results)
            if out is not None:
                results[name] = out
        except Exception as err:  # noqa: BLE001 (one failing section must not lose the rest)
            traceback.print_exc()
            results["errors"][name] = f"{type(err).__name__}: {err}"
        results["section_wall_s"][name] = time.perf_counter() - t0
        results["memory"]["peak_rss_mib_after"][name] = peak_rss_mib()
    results["machine"]["load_average_1min_end"] = _load()
    finalize(results)
    results["wall_s_total"] = time.perf_counter() - t_start
    return results


def finalize(results):
    """Speed-ups against the baselines, the compile times in one place, the peak memory."""
    wr = results.get("wing_rock", {})
    rows = wr.get("batches", [])
    ref = {(r["implementation"], r["runs"]): r["ns_per_run_step"] for r in rows}
    for r in rows:
        if not r["implementation"].startswith("jaxmrac"):
            continue
        for b in BASELINES:
            if (b, r["runs"]) in ref:
                r[f"speedup_vs_{b}"] = ref[b, r["runs"]] / r["ns_per_run_step"]
    comp = {}
    for r in rows:
        if "compile_s" in r and r["implementation"] == "jaxmrac":
            comp[f"wing_rock_{r['dtype']}_n{r['runs']}_s"] = r["compile_s"]
    for r in wr.get("single_run", []):
        comp[f"wing_rock_single_run_save_{str(r['save']).lower()}_s"] = r["compile_s"]
    for b in BASELINES[1:]:
        if f"{b}_compile_s" in wr:
            comp[f"wing_rock_{b}_s"] = wr[f"{b}_compile_s"]
    slug = {"wing rock": "wing_rock", "spacecraft": "spacecraft", "UAV 45-sur.": "uav"}
    for key in ("spacecraft", "uav"):
        for r in results.get(key, {}).get("rows", []):
            name = slug.get(r["system"], r["system"].replace(" ", "_"))
            comp[f"{name}_{r['layout']}_n{r['runs']}_t{r['t_final_s']:g}s_s"] = r["compile_s"]
    mc = {
        (r["runs"], r["call"]): r["wall_s"] for r in results.get("montecarlo", {}).get("rows", [])
    }
    for (n, call), wall in mc.items():
        if call == "first" and (n, "second") in mc:
            comp[f"montecarlo_n{n}_first_minus_second_s"] = wall - mc[n, "second"]
    for r in results.get("gradient", {}).get("rows", []):
        case = r["case"].replace(" ", "_").replace(".", "")
        comp[f"gradient_{case}_{r['mode']}_{r['layout']}_s"] = r["compile_gradient_s"]
    results["compile_s"] = comp
    mem = results.setdefault("memory", {"peak_rss_mib_after": {}})
    after = mem.get("peak_rss_mib_after", {})
    mine = [v for k, v in after.items() if k in JAXMRAC_SECTIONS]
    mem["peak_rss_mib_jaxmrac"] = max(mine) if mine else None
    mem["peak_rss_mib"] = max(after.values()) if after else peak_rss_mib()
    return results


def plain(x):
    """JSON-ready (`jaxmrac._json.plain`), non-finite floats as null."""
    from jaxmrac._json import plain as to_json

    return to_json(x, nonfinite="null")


def write_json(results, path):
    """Write `results` as JSON (plain numbers) to `path`, creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(plain(results), indent=1, allow_nan=False) + "\n")
    return path


# ---------------------------------------------------------------------------- the tables


def _num(x):
    if x is None:
        return "–"
    if abs(x) < 10:
        return f"{x:.2f}"
    if abs(x) < 100:
        return f"{x:.1f}"
    return f"{x:,.0f}"


def _dur(s):
    if s is None:
        return "–"
    if s < 1e-3:
        return f"{1e6 * s:.0f} µs"
    if s < 1.0:
        return f"{1e3 * s:.3g} ms"
    return f"{s:.3g} s"


def _ns(ns):
    return f"{ns / 1e3:.3g} µs" if ns >= 1e3 else f"{ns:.3g} ns"


def _x(r):
    if r is None:
        return "–"
    return f"{r:.2f}×" if r < 1 else f"{r:.1f}×" if r < 10 else f"{r:.0f}×"


def tables(results):
    """The summary as (header, rows) tables of strings, for the screen and for README.md."""
    out = []
    wr = results.get("wing_rock") or {}
    rows = wr.get("batches", [])
    ns = sorted({r["runs"] for r in rows})
    by = {(r["implementation"], r["dtype"], r["runs"]): r for r in rows}
    if rows:
        head = [f"wing rock, {wr.get('t_final_s', 30):g} s at dt = {wr.get('dt_s', 0.005):g} s: "
                "ns per run-step"] + [f"N = {n}" for n in ns]  # fmt: skip
        body = []
        for (impl, dtype), label in LABELS.items():
            if any((impl, dtype, n) in by for n in ns):
                body.append([label] + [_num(by[impl, dtype, n]["ns_per_run_step"])
                                       if (impl, dtype, n) in by else "–" for n in ns])  # fmt: skip
        for dtype, base in (("float64", "numpy"), ("float64", "numba_1_thread"),
                            ("float64", "numba_2_threads"), ("float32", "numba_1_thread")):  # fmt: skip
            # one run is `simulate`'s (simulate_batch pads a batch of 1 to a chunk)
            one = dtype == "float64" and ("jaxmrac_simulate", dtype, 1) in by
            cells = [_x(by.get(("jaxmrac_simulate" if one and n == 1 else "jaxmrac", dtype, n),
                               {}).get(f"speedup_vs_{base}")) for n in ns]  # fmt: skip
            if any(c != "–" for c in cells):
                note = " (N = 1: `simulate`)" if one and 1 in ns else ""
                body.append([f"speed-up of jaxmrac {dtype} over the {SHORT[base]}{note}"] + cells)
        out.append((head, body))
    body = []
    single = {r["save"]: r for r in wr.get("single_run", [])}
    if single:
        body.append([f"one wing-rock run, {wr.get('t_final_s', 30):g} s, `jm.simulate`, "
                     "histories on / off",
                     " / ".join(_dur(single[s]["ms_per_run_best"] / 1e3) for s in (True, False)
                                if s in single)])  # fmt: skip
    big = max(ns, default=None)
    comp = [by.get(("jaxmrac", d, big), {}).get("compile_s") for d in ("float64", "float32")]
    if any(c is not None for c in comp):
        one = single.get(True, {}).get("compile_s")
        body.append([f"compile: wing-rock batch float64 / float32 (N = {big}); one run",
                     f"{_dur(comp[0])} / {_dur(comp[1])}; {_dur(one)}"])  # fmt: skip
    sc = results.get("spacecraft") or {}
    scr = {r["system"]: r for r in sc.get("rows", [])}
    if "spacecraft" in scr:
        r = scr["spacecraft"]
        body.append([f"Ch. 4 spacecraft with noise, {r['runs']} runs × {r['t_final_s']:g} s",
                     f"{_ns(r['ns_per_run_step'])} per run-step "
                     f"({sc['spacecraft_over_wing_rock']:.1f}× the wing rock's "
                     f"{_ns(scr['wing rock']['ns_per_run_step'])} at the same size), "
                     f"compile {_dur(r['compile_s'])}"])  # fmt: skip
    scn = results.get("spacecraft_numba") or {}
    if scn.get("rows"):
        ns_sc = {r["name"]: r["ns_per_run_step"] for r in scn["rows"]}
        jax_ns = next(v for k, v in ns_sc.items() if k.startswith("jaxmrac"))
        body.append([f"Ch. 4 spacecraft, noise off, {scn['runs']:,} runs × {scn['t_final']:g} s: "
                     "jaxmrac against a Numba loop of the same closed loop",
                     f"jaxmrac {_ns(jax_ns)}, Numba 1 / 2 threads "
                     f"{_ns(ns_sc['Numba, 1 thread'])} / {_ns(ns_sc['Numba, 2 threads'])} per "
                     f"run-step: {scn['jaxmrac_over_numba_2_threads']:.2f}× faster than Numba on "
                     "2 threads (issue 12 asks ≥ 3×)"])  # fmt: skip
    for r in (results.get("uav") or {}).get("rows", []):
        body.append([f"Ch. 5 UAV surrogate (45 states, {r['weights']} weights), {r['runs']} runs "
                     f"× {r['t_final_s']:g} s", f"{_ns(r['ns_per_run_step'])} per run-step, "
                     f"compile {_dur(r['compile_s'])}"])  # fmt: skip
    mc = (results.get("montecarlo") or {}).get("rows", [])
    for n in sorted({r["runs"] for r in mc}):
        calls = {r["call"]: r for r in mc if r["runs"] == n}
        first, second = calls.get("first"), calls.get("second")
        text = []
        if first:
            text.append(f"{first['runs_per_s']:,.0f} runs/s including compilation "
                        f"({_dur(first['wall_s'])})")  # fmt: skip
        if second:
            text.append(f"{second['runs_per_s']:,.0f} runs/s warm ({_dur(second['wall_s'])})")
        fresh = calls.get("new process, warm cache")
        if fresh:
            text.append(f"a new process with a warm compilation cache {_dur(fresh['wall_s'])} "
                        f"({_dur(fresh['process_s'])} with its start)")  # fmt: skip
        body.append([f"Monte Carlo, {n:,} wing-rock runs × 30 s, store on", ", ".join(text)])
    grad = (results.get("gradient") or {}).get("rows", [])
    for case in dict.fromkeys(r["case"] for r in grad):
        g = {
            (r["mode"], r["layout"]): r["gradient_over_forward"] for r in grad if r["case"] == case
        }
        parts = []
        for mode in ("forward", "reverse"):
            vals = [
                f"{g[mode, lay]:.3g} ({lay})" for lay in ("trailing", "vmap") if (mode, lay) in g
            ]
            if vals:
                parts.append(f"{mode} mode " + ", ".join(vals))
        steps = next(r["steps"] for r in grad if r["case"] == case)
        rows = [r for r in grad if r["case"] == case and "gradient_ms" in r and "forward_ms" in r]
        if rows:  # (its own forward pass: the same program timed again in another row)
            fastest = min(rows, key=lambda r: r["gradient_ms"])
            parts.append(f"fastest gradient {fastest['gradient_ms']:.3g} ms ({fastest['mode']}, "
                         f"{fastest['layout']}), {fastest['gradient_over_forward']:.3g}× its "
                         f"forward pass of {fastest['forward_ms']:.3g} ms")  # fmt: skip
        body.append([f"gradient (γ, μ) / forward pass of the same layout, {case}, 64 runs × "
                     f"{steps} steps", "; ".join(parts)])  # fmt: skip
    mb = results.get("mu_bar")
    if mb:
        body.append([f"`jm.design.mu_bar`, {mb['states']} states",
                     _dur(mb["ms_per_call_best"] / 1e3)])  # fmt: skip
    st = results.get("startup")
    if st:
        body.append(["`import jaxmrac`; `jaxmrac reproduce --figure 9`: no cache / cache warm",
                     f"{_dur(st.get('import_s'))}; {_dur(st.get('fig9_no_cache_s'))} / "
                     f"{_dur(st.get('fig9_second_s'))}"])  # fmt: skip
    mem = results.get("memory") or {}
    if mem.get("peak_rss_mib") is not None:
        after = mem.get("peak_rss_mib_after", {})
        gib = lambda mib: f"{mib / 1024:.2f} GiB"  # noqa: E731
        text = [gib(mem["peak_rss_mib"])]
        if "baselines" in after and mem.get("peak_rss_mib_jaxmrac") is not None:
            text = [f"{gib(mem['peak_rss_mib_jaxmrac'])} through the jaxmrac measurements",
                    f"{text[0]} with the NumPy loop's histories"]  # fmt: skip
        if next(iter(after), None) == "montecarlo":  # the first section: its peak is its own
            text.insert(0, f"{gib(after['montecarlo'])} after the Monte Carlo studies")
        body.append(["peak memory (the process's max resident set size)", ", ".join(text)])
    if body:
        out.append((["measurement", "result"], body))
    return out


def _line(row, widths):
    right = len(row) > 2  # the number grid; a two-column table is label and text
    cells = (c.rjust(w) if i and right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths)))
    return "  ".join(cells).rstrip()


def render_text(tabs):
    lines = []
    for head, body in tabs:
        widths = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
        top = _line(head, widths)
        lines += (
            [top, "-" * (sum(widths) + 2 * len(widths) - 2)]
            + [_line(r, widths) for r in body]
            + [""]
        )
    return "\n".join(lines)


def render_markdown(tabs):
    lines = []
    for head, body in tabs:
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---"] + ["--:" if len(head) > 2 else "---"] * (len(head) - 1))
                     + "|")  # fmt: skip
        lines += ["| " + " | ".join(r) + " |" for r in body]
        lines.append("")
    return "\n".join(lines)


def git_revision() -> str | None:
    """The checkout's commit (short), with ``+changes`` if tracked files differ from it; None
    outside a git checkout."""
    import subprocess

    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                             capture_output=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, text=True, capture_output=True, check=True).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    return rev + ("+changes" if dirty.strip() else "")


def provenance(results):
    m = results.get("machine", {})
    mode = results.get("mode", "?")
    cmd = "python -m benchmarks --quick" if mode == "quick" else "python -m benchmarks"
    what = ("the quick set: fewer repeats, smaller spacecraft, UAV and Monte Carlo batches"
            if mode == "quick" else "the full set")  # fmt: skip
    date = (results.get("date_utc") or "")[:10]
    if results.get("revision"):
        date += f", at commit {results['revision']}"
    load = [m.get(f"load_average_1min_{k}") for k in ("start", "end")]
    busy = (f" (load average {load[0]:.1f} at the start, {load[1]:.1f} at the end, this run's "
            f"own included)" if None not in load else "")  # fmt: skip
    return (f"From `{cmd}` ({what}) on {m.get('cpu_model') or 'an unnamed CPU'}, "
            f"{m.get('cpu_count', '?')} CPUs, jax {m.get('jax', '?')} "
            f"({m.get('device_count', '?')} {m.get('backend', '')} devices), {date}{busy}; "
            "the NumPy and Numba loops run the same runs in the same process, in float64. "
            "`python -m benchmarks --readme --from PATH` rewrites this table from a results "
            "file.")  # fmt: skip


def readme_block(results):
    return render_markdown(tables(results)) + "\n" + provenance(results) + "\n"


def update_readme(results, readme=README):
    """Write the tables of `results` into `readme` between the two markers (kept); returns the
    new text. Raises ValueError if the markers are missing, repeated or out of order."""
    path = Path(readme)
    text = path.read_text()
    if text.count(START) != 1 or text.count(END) != 1 or text.index(START) > text.index(END):
        raise ValueError(f"{path}: needs one {START} line followed by one {END} line")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    new = f"{head}{START}\n{readme_block(results)}{END}{tail}"
    path.write_text(new)
    return new


# ---------------------------------------------------------------------------- command line


def _parser():
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="the small set: about 7 min on a busy 2-core machine, 5 of them in the "
                   "gradient section (bench_tuning.gradient_ratios(quick=True)); under 3 with "
                   "--skip gradient")  # fmt: skip
    p.add_argument("--json", default=str(DEFAULT_JSON), metavar="PATH",
                   help=f"where to write the results (default {DEFAULT_JSON.relative_to(ROOT)})")  # fmt: skip
    p.add_argument("--skip", action="append", default=[], metavar="SECTION",
                   choices=[n for n, _ in SECTIONS], help="leave a section out (repeatable): "
                   + ", ".join(n for n, _ in SECTIONS))  # fmt: skip
    p.add_argument("--readme", action="store_true",
                   help="measure nothing: write the tables of --from into README.md")  # fmt: skip
    p.add_argument("--from", dest="source", default=str(DEFAULT_JSON), metavar="PATH",
                   help="the results file for --readme (default: the --json default)")  # fmt: skip
    p.add_argument("--readme-file", default=str(README), metavar="PATH",
                   help="the file --readme rewrites (default: the checkout's README.md)")  # fmt: skip
    return p


def main(argv=None):
    args = _parser().parse_args(argv)
    if args.readme:
        try:
            results = json.loads(Path(args.source).read_text())
            update_readme(results, args.readme_file)
        except (OSError, ValueError) as err:
            print(f"python -m benchmarks --readme: {err}", file=sys.stderr)
            return 2
        print(f"wrote the performance table of {args.source} into {args.readme_file}")
        return 0
    plan = PLANS["quick" if args.quick else "full"]
    ctx = {"xla_flags_before": os.environ.get("XLA_FLAGS")}
    import jaxmrac

    # XLA reads its flags when its backend starts: before any JAX computation
    jaxmrac.configure_cpu()
    import jax

    jax.config.update("jax_enable_x64", True)
    sections = sections_for(plan, args.skip)
    if any(n == "gradient" for n, _ in sections):
        try:  # (it calls configure_cpu when imported, which must come before JAX starts)
            from . import bench_tuning

            ctx["bench_tuning"] = bench_tuning
        except Exception as err:  # noqa: BLE001 (reported in the gradient section)
            ctx["bench_tuning"] = err
    results = run(plan, sections, ctx=ctx)
    path = write_json(results, args.json)
    print("\n" + render_text(tables(results)))
    print(provenance(results))
    for name, err in results["errors"].items():
        print(f"section {name} FAILED: {err}", file=sys.stderr)
    print(f"\nwrote {path} ({results['wall_s_total']:.0f} s in all)")
    return 1 if results["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
