"""Start-up and compile time, with and without the persistent compilation cache (issue 10).

Each measurement is a fresh Python process (what a user waits for), run three ways in one
session: without the cache (``--no-cache`` / ``JAXMRAC_NO_CACHE=1``), the first run with an
empty cache folder (it compiles and writes), and the second run (it loads). Reported:

- ``import jaxmrac`` alone (best of 5 processes);
- ``jaxmrac reproduce --figure 9`` wall time (Figs. 9-10: two single runs, the κ × μ batch),
  also with the compilation cache alone (``JAXMRAC_NO_PROGRAM_CACHE=1``: every process traces
  and lowers its programs, `jaxmrac._programs`);
- a Monte Carlo script: a 256-run Chapter 4 spacecraft batch over Λ with noise, 10 s, and the
  time of the batch call inside it (mostly compilation on a first run).

    python benchmarks/bench_startup.py [--json out.json]

Timings vary by up to 2x between runs on a shared 2-core machine; compare the ratios within
one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

MC_SCRIPT = r"""
import time, sys
t0 = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import jaxmrac as jm
if sys.argv[1] == "cache":
    jm.enable_compilation_cache()
import jax.numpy as jnp
base = jm.scenarios.spacecraft(4, noise=True)
lam = jax.random.uniform(jax.random.key(1), (256, 3), minval=0.5, maxval=1.5)
keys = jax.random.split(jax.random.key(0), 256)
t1 = time.perf_counter()
res = jm.simulate_batch(lambda p: base.replace(Lambda=p), 10.0, keys, params=lam)
res.metrics.ise.block_until_ready()
t2 = time.perf_counter()
print(f"{t2 - t1:.3f} {t2 - t0:.3f}")
"""


def _wall(cmd, env) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, out.stdout


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", help="write the numbers to this file")
    args = ap.parse_args(argv)
    py = sys.executable
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, JAXMRAC_CACHE_DIR=os.path.join(tmp, "cache"))
        env.pop("JAXMRAC_NO_CACHE", None)
        off = dict(env, JAXMRAC_NO_CACHE="1")
        results["import_s"] = min(_wall([py, "-c", "import jaxmrac"], env)[0] for _ in range(5))
        results["import_jax_equinox_s"] = min(
            _wall([py, "-c", "import jax.numpy, equinox"], env)[0] for _ in range(5)
        )
        fig = [py, "-m", "jaxmrac.cli", "reproduce", "--figure", "9", "--out", tmp]
        results["fig9_no_cache_s"] = _wall(fig, off)[0]
        results["fig9_first_s"] = _wall(fig, env)[0]
        results["fig9_second_s"] = _wall(fig, env)[0]
        # the compilation cache alone (the traced-program cache off, a cache folder of its own)
        traces = dict(env, JAXMRAC_CACHE_DIR=os.path.join(tmp, "cache_xla_only"),
                      JAXMRAC_NO_PROGRAM_CACHE="1")  # fmt: skip
        results["fig9_xla_cache_only_first_s"] = _wall(fig, traces)[0]
        results["fig9_xla_cache_only_second_s"] = _wall(fig, traces)[0]
        script = os.path.join(tmp, "mc.py")
        with open(script, "w") as f:
            f.write(MC_SCRIPT)
        for name, mode, e in (("no_cache", "off", off), ("first", "cache", env),
                              ("second", "cache", env)):  # fmt: skip
            batch, total = map(float, _wall([py, script, mode], e)[1].split())
            results[f"mc256_{name}_batch_s"] = batch
            results[f"mc256_{name}_process_s"] = total
    results["fig9_second_over_first"] = results["fig9_second_s"] / results["fig9_first_s"]
    results["mc256_batch_second_over_first"] = (
        results["mc256_second_batch_s"] / results["mc256_first_batch_s"]
    )
    width = max(map(len, results))
    for k, v in results.items():
        print(f"{k:<{width}}  {v:8.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main()
