"""Benchmark: this working tree against an earlier commit, in one run, interleaved.

    python benchmarks/compare.py [--rev HEAD~1] [--rounds 5] [--one-core] [--quick]

A refactor must not cost speed. This script checks out `--rev` into a temporary git worktree
and times the same cases, through the stable public API only (`jaxmrac.scenarios`,
`jaxmrac.simulate`, `jaxmrac.sim.simulate_batch`, `eqx.tree_at` on leaves both versions
have), in fresh processes that alternate between the two versions (`--rounds` each), so that
the machine's drift hits both alike:

- the wing rock (§2.4) batch, N = 8192 runs × 6000 steps (30 s), γ, μ and the b-coefficients
  sampled per run, float64 and float32;
- one wing-rock run (`simulate`, N = 1, histories on), 30 s;
- the Chapter 4 spacecraft batch (Fig. 24's loop with noise), 256 runs × 12 000 steps (60 s).

Each row gives the best of its repeats in each process, then the best and the median over the
rounds, and the ratios new / old (below 1: faster). The two versions' results are compared too
(the ISE of every run, bitwise), so that the timing compares like with like.

`--one-core` pins every process to one core (`taskset -c 1`, one host device; wing rock
N = 512, spacecraft N = 64): on the shared 2-core development machine the same call's time
varies by up to 2× between minutes on two cores, far less on one, so a few-percent comparison
is only readable there.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="HEAD~1", help="the commit to compare against")
    ap.add_argument("--rounds", type=int, default=5, help="processes per version")
    ap.add_argument("--repeat", type=int, default=8, help="timed calls per case and process")
    ap.add_argument("--one-core", action="store_true", help="pin to one core (steadier)")
    ap.add_argument("--quick", action="store_true", help="N = 1024, one round")
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds = 1
    with tempfile.TemporaryDirectory() as tmp:
        old = os.path.join(tmp, "old")
        subprocess.run(
            ["git", "-C", ROOT, "worktree", "add", "--detach", old, args.rev],
            check=True, capture_output=True,
        )  # fmt: skip
        try:
            rev = subprocess.run(
                ["git", "-C", old, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
            ).stdout.strip()
            results = {"old": [], "new": []}
            for r in range(args.rounds):
                for name, path in (("old", old), ("new", ROOT)):
                    out = os.path.join(tmp, f"{name}{r}.json")
                    cmd = [sys.executable, os.path.join(HERE, "_compare_case.py"), out,
                           str(args.repeat), "1" if args.quick else "0",
                           "1" if args.one_core else "0"]  # fmt: skip
                    if args.one_core:
                        cmd = ["taskset", "-c", "1"] + cmd
                    env = dict(os.environ, PYTHONPATH=path)
                    env.pop("XLA_FLAGS", None)
                    subprocess.run(cmd, check=True, env=env, cwd=tmp)
                    with open(out) as f:
                        results[name].append(json.load(f))
        finally:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", old],
                           capture_output=True)  # fmt: skip
    report(results, rev, args.one_core)


def report(results, rev, one_core=False):
    import statistics

    cases = list(results["new"][0]["ns"])
    vals = {v: {c: [r["ns"][c] for r in results[v]] for c in cases} for v in results}
    where = "one core" if one_core else "all cores"
    print(f"\nthis tree vs {rev}, {where}, {len(results['new'])} interleaved processes each")
    print(f"  {'case':44s} {'old':>17s} {'new':>17s} {'new/old':>15s}")
    print(f"  {'':44s} {'best':>8s} {'median':>8s} {'best':>8s} {'median':>8s} "
          f"{'best':>7s} {'median':>7s}")  # fmt: skip
    for c in cases:
        o, n = vals["old"][c], vals["new"][c]
        scale = 1e-6 if c.startswith("single") else 1.0
        unit = "ms/call" if c.startswith("single") else "ns/run-step"
        bo, mo = min(o) * scale, statistics.median(o) * scale
        bn, mn = min(n) * scale, statistics.median(n) * scale
        print(f"  {c + ' (' + unit + ')':44s} {bo:8.3f} {mo:8.3f} {bn:8.3f} {mn:8.3f} "
              f"{bn / bo:7.3f} {mn / mo:7.3f}")  # fmt: skip
    same = all(
        results["old"][0]["ise"][c] == results["new"][0]["ise"][c] for c in results["new"][0]["ise"]
    )
    print(f"  results (ISE of every run of every case) bitwise identical: {same}")
    if not same:  # (a deliberate change of the numbers: by how much, per case)
        import numpy as np

        for c in results["new"][0]["ise"]:
            o = np.asarray([float.fromhex(x) for x in results["old"][0]["ise"][c]])
            n = np.asarray([float.fromhex(x) for x in results["new"][0]["ise"][c]])
            rel = np.max(np.abs(n - o) / np.maximum(np.abs(o), 1e-300)) if o.size else 0.0
            print(f"    {c:44s} largest relative ISE difference {rel:.2e}")
    if not same:
        differ = [c for c in results["new"][0]["ise"]
                  if results["old"][0]["ise"][c] != results["new"][0]["ise"][c]]  # fmt: skip
        print(f"  cases whose results differ: {differ}")
    print("  every round, ns per run-step (old | new):")
    for c in cases:
        o = " ".join(f"{r['ns'][c]:.2f}" for r in results["old"])
        n = " ".join(f"{r['ns'][c]:.2f}" for r in results["new"])
        print(f"    {c:40s} {o} | {n}")


if __name__ == "__main__":
    main()
