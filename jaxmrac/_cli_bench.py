"""`jaxmrac bench [--quick] [--json PATH] [--skip SECTION]`: `python -m benchmarks` of the source checkout."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def checkout() -> Path:
    """The folder holding the jaxmrac package (a source checkout has `benchmarks/` there)."""
    return Path(__file__).resolve().parent.parent


def add_parser(sub):
    b = sub.add_parser(
        "bench",
        help="run the benchmark set (python -m benchmarks; needs a source checkout)",
        description="Run the curated benchmarks of a source checkout in one go "
        "(`python -m benchmarks` in the folder above the jaxmrac package): wing-rock batches "
        "against NumPy and Numba loops, compile times, the spacecraft and UAV batches, "
        "gradient/forward ratios, peak memory and Monte Carlo runs per second. Prints a table "
        "and writes a JSON file. Not installed with the package: from a wheel it stops with an "
        "error.",
    )
    b.add_argument("--quick", action="store_true",
                   help="the small set (about 7 minutes on 2 cores) instead of the full one")  # fmt: skip
    b.add_argument("--json", default=None, metavar="PATH",
                   help="where to write the results (default: benchmarks/results/bench.json in "
                   "the checkout)")  # fmt: skip
    b.add_argument("--skip", action="append", default=[], metavar="SECTION",
                   help="leave a section out (repeatable; the sections: python -m benchmarks "
                   "--help)")  # fmt: skip
    return b


def run(args) -> int:
    root = checkout()
    if not (root / "benchmarks" / "__main__.py").is_file():
        print(f"jaxmrac bench: no benchmarks/ folder next to the jaxmrac package (in {root}): "
              "it runs from a source checkout (git clone, then pip install -e .)",
              file=sys.stderr)  # fmt: skip
        return 2
    cmd = [sys.executable, "-m", "benchmarks"]
    if args.quick:
        cmd.append("--quick")
    for section in args.skip:
        cmd += ["--skip", section]
    if args.json:  # relative to where the user is, not to the checkout
        from .cli import _check_out

        path = Path(args.json).resolve()
        problem = (f"--json {args.json} is a folder; give a file name" if path.is_dir()
                   else _check_out(str(path.parent)))  # fmt: skip
        if problem:  # (before the benchmarks' minutes, not after)
            print(f"jaxmrac bench: {problem.replace('--out', '--json folder')}", file=sys.stderr)
            return 2
        cmd += ["--json", str(path)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    return subprocess.run(cmd, cwd=root, env=env).returncode
