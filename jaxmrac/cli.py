"""The jaxmrac command line (every command has ``--help``):

- ``jaxmrac reproduce --all --out DIR``: the thesis figures, the claims report
  (``claims.md``, ``claims.json``); ``--figure N``, ``--list``, ``--format``, ``--dpi``;
- ``jaxmrac mubar SCENARIO``: μ̄ of Lemma 2.2.1 for a scenario's design;
- ``jaxmrac montecarlo SCENARIO --n N --sample NAME=DIST(...) --store PATH``: a study;
- ``jaxmrac tune SCENARIO --params gamma,mu --n-train N --steps K --out DIR``: gradient tuning;
- ``jaxmrac bench [--quick]``: the benchmark set (``python -m benchmarks``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from pathlib import Path


def _parser():
    p = argparse.ArgumentParser(prog="jaxmrac", description=_description(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "reproduce",
        help="reproduce thesis figures into a folder",
        description="Reproduce thesis figures (Figs. 6-35) into a folder, print the number "
        "behind every claim and whether it reproduces, and write the claims report "
        "(DIR/claims.md, DIR/claims.json). Example: jaxmrac reproduce --figure 9 --out figures "
        "--format png,pdf",
    )
    g = r.add_mutually_exclusive_group(required=True)
    g.add_argument("--figure", type=int, action="append", help="thesis figure number (repeatable)")
    g.add_argument(
        "--extra", action="append", help="a non-thesis reproduction, e.g. wing-rock-stability-map"
    )
    g.add_argument("--all", action="store_true", help="every thesis figure and extra")
    g.add_argument("--list", action="store_true", help="list what can be reproduced")
    r.add_argument("--out", default="figures", help="output folder (default: figures/)")
    r.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache (default: on, in "
        "$JAXMRAC_CACHE_DIR or ~/.cache/jaxmrac/xla; JAXMRAC_NO_CACHE=1 also switches it off)",
    )
    r.add_argument("--format", default="png", type=_formats,
                   help="file format(s) of the figures: png, pdf or svg, or several "
                   "comma-separated, e.g. png,pdf (default: png)")  # fmt: skip
    r.add_argument("--dpi", type=_dpi, default=200,
                   help="resolution of PNG figures, dots per inch (default: 200)")  # fmt: skip
    m = sub.add_parser(
        "montecarlo",
        help="a Monte Carlo study of a scenario over sampled parameters",
        description="Run a Monte Carlo study (jaxmrac.montecarlo.run) and print its summary. "
        "Example: jaxmrac montecarlo wing_rock --n 1000 --sample d0='uniform(0.5, 1.5)' "
        "--sample gamma='loguniform(100, 3000)' --t-final 30 --store wr_study",
    )
    add_scenario(m, "--set chapter=4 --set noise=True")
    m.add_argument("--sample", action="append", default=[], metavar="NAME=DIST(...)",
                   help="a parameter and its sampler: uniform(lo, hi), loguniform(lo, hi), "
                   "normal(mean, std), truncnormal(mean, std, lo, hi), latin_hypercube(lo, hi), "
                   "sobol(lo, hi), grid([v1, v2, ...])")  # fmt: skip
    m.add_argument("--n", type=int, default=None, help="number of runs (not with grids only)")
    m.add_argument("--t-final", type=float, default=30.0, help="horizon in s (default 30)")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--chunk-size", type=int, default=None, help="runs per compiled call")
    m.add_argument("--store", default=None, help="a folder for the results (resumes)")
    m.add_argument("--no-progress", action="store_true", help="no progress bar")
    m.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")
    from . import _cli_mubar, _cli_tune

    _cli_mubar.add_parser(sub)
    _cli_tune.add_parser(sub)
    from . import _cli_bench

    _cli_bench.add_parser(sub)
    return p


def _description(doc: str) -> str:
    """The module docstring as plain text for ``--help`` (no reST double backticks)."""
    return doc.replace("``", "")


SCENARIOS = ("wing_rock", "spacecraft", "flexible_uav")


def add_scenario(parser, example: str):
    """The scenario argument and its repeatable ``--set KEY=VALUE`` keyword arguments."""
    parser.add_argument("scenario", choices=SCENARIOS, help="the scenario (jaxmrac.scenarios)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help=f"a scenario keyword argument, e.g. {example}")  # fmt: skip


def _formats(text: str) -> str:
    """``--format``: one or several comma-separated figure formats, checked by argparse."""
    import argparse

    from .figures._plot import _check

    try:
        return ",".join(_check(text, 1)[0])
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _dpi(text: str) -> int:
    """``--dpi``: a whole number of dots per inch in [1, MAX_DPI], checked by argparse (also
    beside ``--list``, which writes no figure: a wrong flag is wrong whatever runs)."""
    import argparse

    from ._validate import MAX_DPI

    try:
        dpi = int(text)
    except ValueError:
        dpi = 0
    if not 0 < dpi <= MAX_DPI:
        raise argparse.ArgumentTypeError(
            f"give a resolution in [1, {MAX_DPI}] dots per inch, e.g. --dpi 300 (got {text!r})"
        )
    return dpi


def pairs(items, flag: str = "--set") -> dict:
    """``KEY=VALUE`` items as a dict, each value a Python literal (parsed, never evaluated);
    a key given twice is an error (which one was meant?)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{flag} {item!r}: write KEY=VALUE")
        key = key.strip()
        if key in out:
            raise ValueError(f"{flag} {key} is given twice; give each key once")
        out[key] = _literal(value.strip(), f"{flag} {key}")
    return out


def flags(message: str, names: dict) -> str:
    """An error of the Python API in the words of the command line: each ``name=value`` of
    `names` (e.g. ``{"n": "--n"}``) as its flag, ``--n value``."""
    import re

    pattern = r"(?<![\w.-])(" + "|".join(map(re.escape, names)) + r")=([^\s,;:)]+)"
    message = re.sub(pattern, lambda m: f"{names[m.group(1)]} {m.group(2)}", message)
    # and a message about one of them that starts with its name: "n must be ..." -> "--n ..."
    lead = re.match(r"(\w+)(?= (?:must|is|needs|cannot)\b)", message)
    if lead and lead.group(1) in names:
        message = names[lead.group(1)] + message[lead.end() :]
    return message


SAMPLERS = ("uniform", "loguniform", "normal", "truncnormal", "latin_hypercube", "sobol", "grid")


def _literal(text: str, what: str):
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        if text.lower().lstrip("+-") in NOT_WORDS:  # (`false` would be a string, and a true one)
            raise ValueError(
                f"{what}: {text!r} is ambiguous; write True, False or None as Python spells "
                "them, and an infinity as 1e999 (or -1e999)"
            ) from None
        import re

        # a bare word is a string: aggregate=cvar, measurement=q, basis=observer-states,
        # model=9-state: letters, digits, '_', '-' and '.', starting with a letter or with a
        # letter other than an exponent's e in it (2-1 and 1e5e are not words)
        if re.fullmatch(r"[^\W\d][\w.-]*", text) or (
            re.fullmatch(r"[0-9][\w.-]*", text) and re.search(r"[^\W\deE]", text)
        ):
            return text
        key = what.split()[-1]
        raise ValueError(
            f"{what}: {text!r} is not a Python literal (a string with other characters goes in "
            f"quotes, inside the shell's: {what.split()[0]} \"{key}='...'\")"
        ) from None


#: bare words that look like another literal: refused, not read as strings
NOT_WORDS = ("true", "false", "none", "null", "inf", "nan", "infinity", "on", "off", "yes", "no")


def _sampler(spec: str):
    """``NAME=DIST(args)`` -> (name, sampler), parsed without evaluating code."""
    import re

    from . import montecarlo as mc

    match = re.fullmatch(r"\s*([A-Za-z_]\w*)\s*=\s*([a-z_]+)\s*\((.*)\)\s*", spec)
    if not match:
        raise ValueError(f"--sample {spec!r}: write NAME=DIST(args), e.g. d0='uniform(0.5, 1.5)'")
    name, dist, args = match.groups()
    if dist not in SAMPLERS:
        raise ValueError(f"--sample {spec!r}: unknown sampler {dist!r}; one of {SAMPLERS}")
    values, keywords = _call_args(args, f"--sample {name}")
    import inspect

    sampler = getattr(mc, dist)
    try:
        inspect.signature(sampler).bind(*values, **keywords)
    except TypeError as err:  # (the sampler's arguments: how many, which names)
        need = ", ".join(inspect.signature(sampler).parameters)
        raise ValueError(f"--sample {name}: {dist} takes ({need}); {err}") from None
    try:
        return name, sampler(*values, **keywords)
    except ValueError as err:  # (the sampler's own check: which --sample it was)
        raise ValueError(f"--sample {name}: {err}") from None


def _call_args(text: str, what: str) -> tuple[list, dict]:
    """The positional and keyword arguments of ``f(text)``, each a Python literal (parsed,
    never evaluated)."""
    import ast

    try:
        call = ast.parse(f"f({text})", mode="eval").body
        values = [ast.literal_eval(a) for a in call.args]
        keywords = {k.arg: ast.literal_eval(k.value) for k in call.keywords}
        if None in keywords or any(isinstance(a, ast.Starred) for a in call.args):
            raise ValueError
    except (ValueError, SyntaxError, TypeError):
        raise ValueError(f"{what}: {text!r} is not a list of Python literals") from None
    return values, keywords


def scenario(name: str, kwargs: dict):
    """The scenario `name` built with `kwargs` (``--set``); an unknown keyword names the
    ones it takes."""
    import inspect

    from . import scenarios

    build = getattr(scenarios, name)
    known = inspect.signature(build).parameters
    unknown = [k for k in kwargs if k not in known]
    if unknown and not any(p.kind == p.VAR_KEYWORD for p in known.values()):
        raise ValueError(
            f"--set: {name} has no keyword {unknown[0]!r}; it takes {', '.join(known)}"
        )
    return build(**kwargs)


def samples_of(specs) -> dict:
    """The ``--sample`` options as ``{name: sampler}``; a name given twice is an error."""
    out = {}
    for spec in specs:
        name, s = _sampler(spec)
        if name in out:
            raise ValueError(f"--sample {name} is given twice; give each name once")
        out[name] = s
    return out


def _caches(no_cache: bool):
    """Turn on the persistent compilation cache (a second run loads its compiled programs:
    `benchmarks/bench_startup.py`) unless `no_cache`; returns the context in which the
    command's traced programs are kept too (`jaxmrac._programs`, in ``programs/`` of the
    cache's folder; ``JAXMRAC_NO_PROGRAM_CACHE=1`` keeps the compilation cache only)."""
    if no_cache:
        return contextlib.nullcontext()
    from ._xla import enable_compilation_cache

    folder = enable_compilation_cache()
    keep_traces = os.environ.get("JAXMRAC_NO_PROGRAM_CACHE", "").strip() in ("", "0")
    if folder is None or not keep_traces:
        return contextlib.nullcontext()
    from . import _programs

    return _programs.using(Path(folder) / "programs")


def _montecarlo(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    caches = _caches(args.no_cache)
    from . import configure_cpu, montecarlo

    try:
        configure_cpu()  # one XLA device per core (a fresh `jaxmrac` process), as `tune`
    except RuntimeError:
        pass  # JAX already started in this process (main() called from Python): as it is
    try:
        kwargs = pairs(args.set)
        if not args.sample:
            raise ValueError("give at least one --sample NAME=DIST(...)")
        samples = samples_of(args.sample)
        if args.store is not None and Path(args.store).is_file():
            raise ValueError(f"--store {args.store} is a file; give a folder")
        system = scenario(args.scenario, kwargs)
        with caches:
            study = montecarlo.run(system, samples, args.t_final, n=args.n, seed=args.seed,
                                   chunk_size=args.chunk_size, store=args.store,
                                   progress=not args.no_progress)  # fmt: skip
    except (ValueError, TypeError) as err:
        words = {"n": "--n", "t_final": "--t-final", "seed": "--seed",
                 "chunk_size": "--chunk-size", "store": "--store"}  # fmt: skip
        print(f"jaxmrac montecarlo: {flags(str(err), words)}", file=sys.stderr)
        return 2
    print(study.summary())
    if args.store is not None:
        print(f"results in {args.store}/ (jaxmrac.montecarlo.open_study, or xarray.open_zarr "
              "of its results.zarr with consolidated=False)")  # fmt: skip
    return 0


def _check_out(out: str) -> str | None:
    """Why `out` cannot take the figures (None if it can): checked, and created, before any
    simulation runs, so that a typo costs a second, not the whole reproduction."""
    import tempfile

    path = Path(out)
    if path.exists() and not path.is_dir():
        return f"--out {out} is a file, not a folder; give a folder (it is created if needed)"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return f"--out {out}: cannot create the folder ({err.strerror or err})"
    try:
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as err:
        return f"--out {out}: cannot write into the folder ({err.strerror or err})"
    return None


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "montecarlo":
        return _montecarlo(args)
    if args.command == "tune":
        from . import _cli_tune

        return _cli_tune.run(args, _check_out)
    if args.command == "mubar":
        from . import _cli_mubar

        return _cli_mubar.run(args)
    if args.command == "bench":
        from . import _cli_bench

        return _cli_bench.run(args)
    if not args.list:
        problem = _check_out(args.out)
        if problem:
            print(f"jaxmrac: {problem}", file=sys.stderr)
            return 2
    # Entry points that reproduce the thesis run in float64 (docs/architecture.md); the library itself
    # never flips the precision.
    import jax

    jax.config.update("jax_enable_x64", True)
    programs = _caches(args.no_cache)
    from . import figures

    if args.list:
        for n in sorted(figures.FIGURES):
            print(f"figure {n}: {figures.CATALOG[n].caption}")
        for name in figures.EXTRAS:
            print(f"extra {name}: {figures.EXTRA_CAPTIONS[name]}")
        return 0
    if args.all:
        targets = [figures.FIGURES[n] for n in sorted(figures.FIGURES)]
        targets += list(figures.EXTRAS.values())
    elif args.figure:
        unknown = [n for n in args.figure if n not in figures.FIGURES]
        if unknown:  # a clear error before any work
            print(
                f"no reproduction for figure {unknown}; available: {sorted(figures.FIGURES)}",
                file=sys.stderr,
            )
            return 2
        targets = [figures.FIGURES[n] for n in args.figure]
    else:
        unknown = [e for e in args.extra if e not in figures.EXTRAS]
        if unknown:
            print(f"unknown extra {unknown}; available: {sorted(figures.EXTRAS)}", file=sys.stderr)
            return 2
        targets = [figures.EXTRAS[e] for e in args.extra]
    seen, reports = set(), []
    from tqdm import tqdm

    todo = [t for t in targets if not (t in seen or seen.add(t))]
    with programs, figures.save_options(args.format, dpi=args.dpi):
        for target in tqdm(todo, desc="reproducing", unit="fig", disable=len(todo) < 2):
            t0 = time.perf_counter()
            report = figures.load(target)(args.out)
            reports.append(report)
            tqdm.write("\n".join(report.lines()) + f"\n  ({time.perf_counter() - t0:.1f} s)")
    # substitute settings and surrogate-model numbers are counted apart from reproductions
    # (a run of some figures into a folder that has a report updates theirs, keeps the rest)
    pj, pm = figures.write_claims(reports, args.out, figures.CATALOG, merge=not args.all)
    line = figures.summary_line(reports)
    whole = json.loads(pj.read_text())["summary"]["line"]
    if whole != line:  # (the report holds figures of an earlier run too)
        line = f"this run: {line}\nthe report in {pj.name}, with earlier figures kept: {whole}"
    print(f"\n{line}; figures and the claims report ({pm.name}, {pj.name}) in "
          f"{Path(args.out)}/")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
