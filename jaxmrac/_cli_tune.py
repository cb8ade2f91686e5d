"""`jaxmrac tune SCENARIO --params gamma,mu --n-train N --steps K --out DIR` (jaxmrac.tuning)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
from pathlib import Path

from ._json import plain


def add_parser(sub):
    from .cli import add_scenario

    t = sub.add_parser(
        "tune",
        help="tune gains of a scenario by gradient descent through the simulation",
        description="Tune named gains (jaxmrac.tuning.tune) on sampled training runs, report "
        "them on fresh held-out runs, and write DIR/tuning.json and DIR/tuning_curves.png. "
        "Example: jaxmrac tune wing_rock --set mu=85.0 --params gamma,mu "
        "--sample delta_gain='uniform(0.8, 1.2)' --n-train 32 --steps 100 --t-final 30 --out tuned",
    )
    add_scenario(t, "--set mu=85.0")
    t.add_argument("--params", default="gamma,mu",
                   help="names to tune, comma-separated (default gamma,mu; the Python API's "
                   "default is gamma, sigma, mu): any of system.parameters(), for wing_rock "
                   "also kappa, the observer speed-up, through its design")  # fmt: skip
    t.add_argument("--sample", action="append", default=[], metavar="NAME=DIST(...)",
                   help="a sampled parameter of the training and held-out runs (as for "
                   "jaxmrac montecarlo)")  # fmt: skip
    t.add_argument("--cost", action="append", default=[], metavar="KEY=VALUE",
                   help="a jaxmrac.tuning.Cost field (a Python literal, or a bare word for a "
                   "string), e.g. --cost rate=0.01 --cost t0=5 --cost aggregate=cvar")  # fmt: skip
    t.add_argument("--n-train", type=int, default=32, help="training runs per step (32)")
    t.add_argument(
        "--n-validation",
        type=int,
        default=None,
        help="held-out runs (default: as many as --n-train; 0: no held-out report)",
    )
    t.add_argument("--steps", type=int, default=100, help="optimiser steps (100)")
    t.add_argument("--lr", type=float, default=0.05, help="Adam's learning rate (0.05)")
    t.add_argument("--mode", choices=("auto", "forward", "reverse"), default="auto",
                   help="gradients by forward or reverse mode (auto: forward for <= 12 scalars)")  # fmt: skip
    t.add_argument("--keep", choices=("best", "last"), default="best",
                   help="the result: the point of lowest training cost (best) or the last step")  # fmt: skip
    t.add_argument("--t-final", type=float, default=30.0, help="horizon in s (default 30)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="tuning", help="output folder (default tuning/)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")
    return t


def run(args, check_out) -> int:
    # the first folder of --out that does not exist yet: removed again, if still empty, after
    # a bad argument (check_out creates it and its parents)
    created = next((p for p in [*reversed(Path(args.out).parents), Path(args.out)]
                    if not p.exists()), None)  # fmt: skip
    problem = check_out(args.out)
    if problem:
        print(f"jaxmrac tune: {problem}", file=sys.stderr)
        return 2
    import jax

    jax.config.update("jax_enable_x64", True)
    if not args.no_cache:
        from ._xla import enable_compilation_cache

        enable_compilation_cache()
    import optax

    from . import configure_cpu, scenarios, tuning
    from .cli import flags, pairs, samples_of, scenario

    try:
        configure_cpu()  # one XLA device per core (a fresh `jaxmrac` process)
    except RuntimeError:
        pass  # JAX already started in this process (main() called from Python): as it is
    try:
        if args.steps < 1:
            raise ValueError(f"--steps must be at least 1, got {args.steps}")
        if args.n_train < 1:
            raise ValueError(f"--n-train must be at least 1, got {args.n_train}")
        if args.n_validation is not None and args.n_validation < 0:
            raise ValueError(f"--n-validation must be at least 0, got {args.n_validation}")
        kwargs = pairs(args.set)
        fields = pairs(args.cost, "--cost")
        known = [f.name for f in dataclasses.fields(tuning.Cost)]
        unknown = [k for k in fields if k not in known]
        if unknown:
            raise ValueError(f"--cost {unknown[0]}: not a field of jaxmrac.tuning.Cost; it has "
                             f"{', '.join(known)}")  # fmt: skip
        cost = tuning.Cost(**fields)
        samples = samples_of(args.sample)
        if not (math.isfinite(args.lr) and args.lr > 0):
            raise ValueError(f"--lr must be a finite number > 0, got {args.lr}")
        names = tuple(k.strip() for k in args.params.split(",") if k.strip())
        system = scenario(args.scenario, kwargs)
        if args.scenario == "wing_rock" and "kappa" in names:  # the design's observer speed
            kappa = scenarios.wing_rock_observer_speed(kwargs.get("kappa", 8.0))
            names = tuple(kappa if k == "kappa" else k for k in names)
        res = tuning.tune(system, names, t_final=args.t_final, samples=samples or None,
                          n=args.n_train, seed=args.seed, cost=cost, steps=args.steps,
                          optimizer=optax.adam(args.lr), validation=args.n_validation,
                          mode=args.mode, keep=args.keep,
                          progress=not args.no_progress)  # fmt: skip
    except (ValueError, TypeError) as err:
        words = {"n": "--n-train", "validation": "--n-validation", "t_final": "--t-final",
                 "seed": "--seed", "params": "--params"}  # fmt: skip
        fields = "|".join(f.name for f in dataclasses.fields(tuning.Cost))
        text = re.sub(rf"\bCost ({fields})\b", r"--cost \1", str(err))  # (a field of --cost)
        print(f"jaxmrac tune: {flags(text, words)}", file=sys.stderr)
        if created is not None:
            _remove_empty(Path(args.out), created)
        return 2
    out = Path(args.out)
    write_json(res, out / "tuning.json", scenario=args.scenario, scenario_kwargs=kwargs,
               samples={k: repr(v) for k, v in samples.items()})  # fmt: skip
    res.plot(out / "tuning_curves.png")
    print(res)
    print(f"history, values and the held-out report in {out / 'tuning.json'}; "
          f"curves in {out / 'tuning_curves.png'}")  # fmt: skip
    return 0


def _remove_empty(path: Path, top: Path) -> None:
    """Remove `path` and its parents up to `top`, each only while it is an empty folder."""
    while path.is_dir() and not any(path.iterdir()):
        path.rmdir()
        if path == top:
            return
        path = path.parent


def write_json(res, path: Path, **extra):
    """A `TuneResult` as plain JSON (no pickles): settings, values, the system parameters they
    set (``scenario(**scenario_kwargs).replace(**parameters)`` rebuilds the tuned loop),
    history, report."""
    report = {arm: {k: v for k, v in r.items() if k not in ("per_run_cost", "ise", "status")}
              for arm, r in res.report.items()}  # fmt: skip
    doc = dict(settings=res.settings, initial=res.initial, values=res.values,
               parameters=res.parameters, history=res.history, report=report, **extra)  # fmt: skip
    path.write_text(json.dumps(plain(doc), indent=1, allow_nan=False))
