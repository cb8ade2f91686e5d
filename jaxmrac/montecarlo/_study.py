r"""`run`: a Monte Carlo study of a closed loop over named, sampled parameters, chunk by chunk.

A study is the closed loop, the sampled names and their per-run values, one noise key per run,
the horizon and the metrics. `run` draws the values (`_samplers`), checks them against each
name's range before anything runs, then runs the study in chunks of `chunk_size` runs through
one `compile_batch` runner over all local devices (compiled once), with a progress bar, and,
given a `store`, writes each chunk to it as it finishes (`_store`), so that a killed study
resumes where it stopped.

Run $i$ has the key `fold_in(key(seed), i)`: its noise does not depend on the chunking, and a
paired comparison of two arms (`compare`) run with the same samples and seed sees the same
noise in run $i$ of each.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate
from ..sim import _layout
from ..sim._batch import BatchRunner
from ..sim.metrics import check_user_metrics, rate_rms
from ..sim.status import Status
from ..sim.system import ClosedLoop
from ._samplers import Sampler, grid, name_rng

#: the streamed metrics every study records (`jaxmrac.sim.Metrics`)
METRICS = ("ise", "max_abs_error", "max_abs_u", "control_rate_rms", "status", "t_diverged")


@dataclasses.dataclass(frozen=True)
class _Replace:
    """make(shared, values) = shared.replace(**values) (hashable: compiled code is reused for
    every study over the same names)."""

    names: tuple

    def __call__(self, shared, values):
        return shared.replace(**{n: values[n] for n in self.names})


@dataclasses.dataclass(frozen=True)
class _Make:
    fn: Callable

    def __call__(self, shared, values):
        return self.fn(values)


@dataclasses.dataclass
class Study:
    """The results of `run`: one row per run.

    Attributes:
        samples: the sampled values by name, arrays of shape `(n, *shape)`.
        metrics: the metrics by name, arrays of shape `(n,)` (`METRICS` and the user's);
            ``status`` holds `jaxmrac.sim.Status` codes.
        settings: the study's specification (JSON): horizon, seed, samplers, system hash.
        units: the unit of each sample and metric name where one is known
            (`jaxmrac.sim.ClosedLoop.units`; a make function's own names have none), for
            axis labels; kept in a store as each variable's ``units`` attribute (a display
            string such as ``"rad² s"``, as xarray's plots show it; not a UDUNITS string).
    """

    samples: dict
    metrics: dict
    settings: dict
    units: dict = dataclasses.field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.metrics["status"].shape[0])

    @property
    def bounded(self) -> np.ndarray:
        """Which runs ran to the end (``status == Status.ok``)."""
        return self.metrics["status"] == int(Status.ok)

    @property
    def ran(self) -> np.ndarray:
        """Which runs have results (a store read before its study finished has runs of chunks
        not yet written: status -1, NaN metrics)."""
        return self.metrics["status"] >= 0

    @property
    def complete(self) -> bool:
        return bool(np.all(self.ran))

    def to_xarray(self):
        """An `xarray.Dataset` over the dimension ``run``: the samples (a parameter with
        entries gets dimensions ``{name}_0``, …), every metric, the settings as attributes, and
        each variable's unit (where known) as its ``units`` attribute (a display string,
        which xarray's own plots put in their labels)."""
        import xarray as xr

        data = {}
        for name, v in self.samples.items():
            dims = ("run",) + tuple(f"{name}_{i}" for i in range(v.ndim - 1))
            data[name] = (dims, v, _unit_attrs(self.units, name))
        for name, v in self.metrics.items():
            data[name] = (("run",), v, _unit_attrs(self.units, name))
        ds = xr.Dataset(data, coords={"run": np.arange(self.n)})
        ds.attrs["jaxmrac_study"] = json.dumps(self.settings, sort_keys=True)
        # the settings one reads most, as plain attributes too (numbers and strings, which
        # netCDF and zarr keep; the whole specification stays in the JSON above)
        for k in ("n", "seed", "t_final", "chunk_size", "study_id"):
            v = self.settings.get(k)
            if isinstance(v, (int, float, str)) and not isinstance(v, bool):
                ds.attrs[k] = v
        for k, spec in (self.settings.get("samplers") or {}).items():
            ds.attrs[f"sampler_{k}"] = spec if isinstance(spec, str) else json.dumps(spec)
        return ds

    def to_pandas(self):
        """A `pandas.DataFrame`, one row per run: the samples (entries as ``name[i]``) and the
        metrics, ``status`` as the `Status` names."""
        import pandas as pd

        cols = {}
        for name, v in self.samples.items():
            if v.ndim == 1:
                cols[name] = v
            else:
                flat = v.reshape(v.shape[0], -1)
                for j in range(flat.shape[1]):
                    cols[f"{name}[{j}]"] = flat[:, j]
        for name, v in self.metrics.items():
            cols[name] = v
        df = pd.DataFrame(cols)
        df["status"] = [Status(int(s)).name if s >= 0 else "not_run" for s in
                        self.metrics["status"]]  # fmt: skip
        return df

    def summary(self, quantiles=(0.05, 0.5, 0.95), worst: int = 5, by: str = "ise"):
        """The fraction of runs stopped by cause (with 95 % Wilson intervals), quantiles of
        each metric over the **bounded** runs only (a stopped run's metrics are truncated at
        its stop and never enter them), the `worst` bounded runs by metric `by` with their
        sample values, and as many of the stopped runs that stopped first (cause, time and
        sample values). Returns a `Summary` (printable)."""
        if isinstance(quantiles, (str, bytes)) or not np.iterable(quantiles):
            raise ValueError(f"quantiles must be a sequence of levels in [0, 1], got {quantiles!r}")
        qs = [_validate.number("quantiles", q, "nonnegative", what="a level") for q in quantiles]
        if any(q > 1 for q in qs):
            raise ValueError(f"quantiles must be levels in [0, 1], got {list(quantiles)}")
        worst = _validate.integer("worst", worst, 0)
        return Summary.of(self, tuple(qs), worst, by)


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion k/n (95 % by default)."""
    k, n = _validate.integer("k", k, 0), _validate.integer("n", n, 0)
    if not 0 <= k <= n:
        raise ValueError(f"wilson needs 0 <= k <= n (k of n runs), got k={k}, n={n}")
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


@dataclasses.dataclass
class Summary:
    """What `Study.summary` returns: `n`, `stopped` (cause -> (count, fraction, (lo, hi))),
    `quantiles` (metric -> {q: value}, bounded runs), `worst` (rows: run, metric, samples),
    `units` (the study's, printed beside the quantiles), `earliest_stopped` (rows: run,
    cause, t_diverged, samples: the stopped runs that stopped first, where to look for what
    breaks the loop)."""

    n: int
    stopped: dict
    quantiles: dict
    worst: list
    by: str
    not_run: int = 0
    units: dict = dataclasses.field(default_factory=dict)
    earliest_stopped: list = dataclasses.field(default_factory=list)

    @classmethod
    def of(cls, study: Study, qs, n_worst, by):
        if by in ("status", "t_diverged"):  # (a cause code, and inf for every bounded run)
            raise ValueError(
                f"by={by!r} does not rank bounded runs (the stopped ones are listed apart, by "
                "time and cause): give a metric such as 'ise'"
            )
        if by not in study.metrics:
            raise ValueError(f"by={by!r} is not a metric of this study: {sorted(study.metrics)}")
        st = study.metrics["status"][study.ran]  # (the runs of a partial store that ran)
        n = int(st.shape[0])
        stopped = {}
        for s in Status:
            if s == Status.ok:
                continue
            k = int(np.sum(st == int(s)))
            stopped[s.name] = (k, k / n if n else float("nan"), wilson(k, n))
        k_all = int(np.sum(st != int(Status.ok)))
        stopped["any"] = (k_all, k_all / n if n else float("nan"), wilson(k_all, n))
        not_run = int(study.n - n)
        ok = study.bounded
        quant = {}
        for name, v in study.metrics.items():
            if name in ("status", "t_diverged"):
                continue
            vals = np.asarray(v, dtype=float)[ok]
            quant[name] = {q: quantile(vals, q) for q in qs}
        idx = np.nonzero(ok)[0]
        order = idx[np.argsort(-np.asarray(study.metrics[by])[idx], kind="stable")][:n_worst]
        worst = [(int(i), float(study.metrics[by][i]),
                  {k: np.asarray(v[i]).tolist() for k, v in study.samples.items()})
                 for i in order]  # fmt: skip
        status = np.asarray(study.metrics["status"])
        gone = np.nonzero(study.ran & (status != int(Status.ok)))[0]
        t_div = np.asarray(study.metrics.get("t_diverged", np.full(study.n, np.nan)), float)
        first = gone[np.argsort(t_div[gone], kind="stable")][:n_worst]
        earliest = [(int(i), Status(int(status[i])).name, float(t_div[i]),
                     {k: np.asarray(v[i]).tolist() for k, v in study.samples.items()})
                    for i in first]  # fmt: skip
        return cls(n, stopped, quant, worst, by, not_run, dict(study.units), earliest)

    def __str__(self):
        lines = [f"{self.n} runs"]
        if self.not_run:
            lines[0] += f" ({self.not_run} more not run yet: a partial store)"
        for cause, (k, f, (lo, hi)) in self.stopped.items():
            if k or cause == "any":
                lines.append(f"  stopped ({cause}): {k} = {100 * f:.2f} % "
                             f"[95 % Wilson {100 * lo:.2f}, {100 * hi:.2f}]")  # fmt: skip
        if self.quantiles:
            qs = list(next(iter(self.quantiles.values())))
            head = "  ".join(f"q{100 * q:g}".rjust(11) for q in qs)
            lines.append(f"  bounded runs: {'metric':20s} {head}  unit")
            for name, row in self.quantiles.items():
                vals = "  ".join(f"{row[q]:11.4g}" for q in qs)
                lines.append(f"                {name:20s} {vals}  {self.units.get(name, '')}"
                             .rstrip())  # fmt: skip
        if self.worst:
            unit = self.units.get(self.by, "")
            lines.append(f"  worst bounded runs by {self.by}:")
            for i, v, s in self.worst:
                lines.append(f"    run {i}: {self.by} = {v:.4g}{' ' + unit if unit else ''}  {s}")
        if self.earliest_stopped:
            lines.append("  earliest stopped runs:")
            for i, cause, t, s in self.earliest_stopped:
                lines.append(f"    run {i}: {cause} at t = {t:.4g} s  {s}")
        return "\n".join(lines)


def quantile(values: np.ndarray, q: float) -> float:
    """NumPy's (linear) quantile, and right where values are infinite (a settling time that
    never came: NumPy's interpolation gives NaN for inf − inf and for 0 · inf); NaN if there
    are no values."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan")
    with np.errstate(invalid="ignore"):
        r = float(np.quantile(values, q))
    if np.isnan(r) and not np.isnan(values).any():  # an infinity among the neighbours
        s = np.sort(values)
        h = (s.size - 1) * q
        lo, hi = math.floor(h), math.ceil(h)
        r = float(s[lo] if h == lo or np.isinf(s[lo]) else s[hi])
    return r


def draw(system, samples: dict, n: int | None, seed: int) -> tuple[dict, int]:
    """The per-run values of every name of `samples` (samplers drawn, arrays checked) and `n`.

    Grid names form their full factorial (first name slowest); the other samplers draw `n`
    values each (with grids, `n` must be None or the factorial's size)."""
    if not isinstance(samples, dict) or not samples:
        raise ValueError("samples must be a non-empty dict {parameter name: values or sampler}")
    _check_seed(seed)
    shapes = _shapes(system, samples)
    grids = {k: s for k, s in samples.items() if isinstance(s, grid)}
    out = {}
    if grids:
        pts = [grids[k].points(shapes[k]) for k in grids]
        size = math.prod(p.shape[0] for p in pts)
        if n is not None and n != size:
            raise ValueError(
                f"n={n!r} but the grid names {list(grids)} make a full factorial of {size} runs: "
                f"give n={size}"
            )
        n = size
        _check_memory(n, shapes)
        idx = np.indices([p.shape[0] for p in pts]).reshape(len(pts), -1)
        for (k, _), p, i in zip(grids.items(), pts, idx):
            out[k] = np.array(p[i], dtype=float)
    given = {k: v for k, v in samples.items() if not isinstance(v, Sampler)}
    for k, v in given.items():
        a = None
        if not (isinstance(v, (str, bytes, bool, type)) or callable(v)):
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                pass
        if a is None or np.asarray(v).dtype == bool:
            hint = " (a sampler class: call it, e.g. jm.montecarlo.uniform(0.8, 1.2))" if (
                isinstance(v, type)
            ) else ""  # fmt: skip
            raise ValueError(
                f"samples[{k!r}] must be a sampler or an array of per-run numbers, got {v!r}{hint}"
            )
        if a.shape[1:] != shapes[k] or a.ndim != len(shapes[k]) + 1:
            raise ValueError(
                f"samples[{k!r}] must have shape ({', '.join(['n', *map(str, shapes[k])])}) (one "
                "value per run), got "
                f"{a.shape}"
            )
        if n is not None and a.shape[0] != n:
            raise ValueError(f"samples[{k!r}] has {a.shape[0]} runs, the study has n={n!r}")
        n = a.shape[0]
        out[k] = a
    if n is None:
        raise ValueError("n is needed when every name has a sampler (how many runs to draw)")
    n = _validate.integer("n", n, 1)
    _check_memory(n, shapes)
    from ._samplers import QMC, joint_design

    for kind in QMC:  # one design over all the names of each kind
        named = {k: (s, shapes[k]) for k, s in samples.items() if isinstance(s, kind)}
        if named:
            out.update(joint_design(kind, n, named, seed))
    for k, s in samples.items():
        if isinstance(s, Sampler) and not isinstance(s, (grid, *QMC)):
            out[k] = np.asarray(s.draw(n, shapes[k], name_rng(seed, k)), dtype=float)
    _check_ranges(system, out)
    return {k: out[k] for k in samples}, n


def _check_memory(n: int, shapes: dict) -> None:
    """A study holds its samples, metrics and keys on the host (float64, all runs): refuse one
    larger than this machine's memory before drawing anything (else a NumPy MemoryError)."""
    per_run = 8 * (sum(math.prod(s) for s in shapes.values()) + len(METRICS) + 2)
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # (no sysconf: not checked)
        return
    if n * per_run > have:
        raise ValueError(
            f"n={n} runs need {n * per_run / 2**30:.3g} GiB of host memory for their samples, "
            f"metrics and keys ({per_run} bytes per run), more than this machine's "
            f"{have / 2**30:.3g} GiB; split the study into several of fewer runs (a seed or a "
            "store each)"
        )


def _shapes(system, samples) -> dict:
    if isinstance(system, ClosedLoop):
        params = system.parameters()
        unknown = [k for k in samples if k not in params]
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; this system has: {sorted(params)}")
        return {k: tuple(np.shape(params[k])) for k in samples}
    # the function form: the shape is what the values give (scalars unless given as arrays)
    shapes = {}
    for k, s in samples.items():
        if isinstance(s, grid):
            v = np.asarray(s.values)
            shapes[k] = tuple(v.shape[1:])
        elif isinstance(s, Sampler):
            shapes[k] = tuple(np.broadcast_shapes(*(np.shape(getattr(s, f.name))
                                                    for f in dataclasses.fields(s))))  # fmt: skip
        else:
            shapes[k] = tuple(np.shape(s)[1:])
    return shapes


def _check_ranges(system, values):
    """Each name's values in its range (`Parameter.range`): before anything runs."""
    if not isinstance(system, ClosedLoop):
        return
    specs = system.parameter_specs()
    for k, v in values.items():
        p = specs[k]
        _validate.check(f"samples[{k!r}]", v, p.range, finite=p.finite, what=p.doc)


def _check_seed(seed) -> None:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise ValueError(f"seed must be a nonnegative integer below 2**63, got {seed!r}")


def run_keys(seed: int, n: int):
    """One key per run: run i gets `fold_in(key(seed), i)`."""
    _check_seed(seed)
    n = _validate.integer("n", n, 0)
    return _fold_in_each(jax.random.key(int(seed)), jnp.arange(n))


@jax.jit
def _fold_in_each(base, runs):
    """`fold_in(base, i)` for each run i (one compiled program, not one per operation)."""
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(runs)


def system_hash(system) -> str:
    """A hash of a closed loop's structure and values (two studies of the same loop agree, also
    in another process: a function held by the system counts by its qualified name, not by its
    address)."""
    leaves, treedef = jax.tree_util.tree_flatten(system)
    h = hashlib.sha256(re.sub(r" at 0x[0-9a-fA-F]+", "", str(treedef)).encode())
    for x in leaves:
        if eqx.is_array_like(x):
            _update_with_array(h, x)
        else:  # (a callable or another object held as a leaf)
            h.update(_name_of(x).encode())
    return h.hexdigest()[:16]


def _update_with_array(h, a) -> None:
    """Add an array's shape, dtype and bytes to the hash `h`."""
    a = np.asarray(a)
    h.update(str((a.shape, a.dtype)).encode())
    h.update(np.ascontiguousarray(a).tobytes())


def _name_of(x) -> str:
    t = type(x)
    own = f"{getattr(x, '__module__', '')}.{getattr(x, '__qualname__', '')}"
    return f"{t.__module__}.{t.__qualname__}:{own}" if callable(x) else repr(x)


def make_hash(make, probe=None) -> str | None:
    """A hash of a `make` function, or None if it cannot be pickled (a lambda, a local function).

    It hashes the pickle (an instance of a class pickles with the system it holds; a
    module-level function pickles by its *name* only), the function's code, and `probe`, the
    system it builds for the first run: so that a module-level function whose code, or whose
    global base system (``BASE = wing_rock(mu=85)``), changed between two runs of a script is
    a different study."""
    import pickle

    try:
        blob = pickle.dumps(make)
    except Exception:  # (pickle raises several kinds)
        return None
    h = hashlib.sha256(blob)
    code = getattr(make, "__code__", None) or getattr(type(make).__call__, "__code__", None)
    if code is not None:
        h.update(_code_bytes(code))
    if probe is not None:
        h.update(system_hash(probe).encode())
    return h.hexdigest()[:16]


def _code_bytes(code) -> bytes:
    """A code object's bytecode, names and constants, the same in every process: nested code
    objects recursively (the repr of a code object holds its address), the members of a
    frozenset sorted (their order follows the string hash, which is seeded per process)."""
    return b"\0".join([code.co_code, repr(code.co_names).encode(),
                       *(_const_bytes(c) for c in code.co_consts)])  # fmt: skip


def _const_bytes(c) -> bytes:
    if hasattr(c, "co_code"):
        return _code_bytes(c)
    if isinstance(c, (frozenset, set)):
        return b"{" + b",".join(sorted(_const_bytes(x) for x in c)) + b"}"
    if isinstance(c, tuple):
        return b"(" + b",".join(_const_bytes(x) for x in c) + b")"
    return repr(c).encode()


def _hash_arrays(arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        _update_with_array(h, a)
    return h.hexdigest()[:16]


#: 2: a `make` function is hashed with its code and the system it builds for the first run
#: (`make_hash`); stores written before have no version, and the hash of the pickle alone
SYSTEM_HASH_VERSION = 2


def specification(system, samples, n, seed, t_final, chunk_size, metrics, values, keys=None,
                  study_id=None, probe=None) -> dict:  # fmt: skip
    """The study's JSON specification: what identifies it (the store refuses to resume a
    study whose specification differs); `probe`: what a `make` function builds for the first
    run (`make_hash`)."""
    if isinstance(system, ClosedLoop):
        ident = system_hash(system)
    else:
        ident = make_hash(system, probe)
    return {
        "n": int(n),
        "seed": int(seed),
        "keys": None
        if keys is None
        else _hash_arrays([jax.random.key_data(keys) if _typed(keys) else keys]),
        "t_final": float(t_final),
        "chunk_size": int(chunk_size),
        "names": list(samples),
        "samplers": {
            k: s.spec() if isinstance(s, Sampler) else "given" for k, s in samples.items()
        },  # fmt: skip
        "values_hash": _hash_arrays([values[k] for k in sorted(values)]),
        "system": ident,
        "system_hash_version": SYSTEM_HASH_VERSION,
        "study_id": study_id,
        "metrics": list(metrics),
        "metrics_hash": hashlib.sha256(
            repr([(k, repr(metrics[k])) for k in metrics]).encode()
        ).hexdigest()[:16],
    }


def _typed(keys) -> bool:
    return jnp.issubdtype(jnp.asarray(keys).dtype, jax.dtypes.prng_key)


#: what a study's column may be called: a zarr array's name in its store (no path separator,
#: not hidden, not '.' or '..')
_COLUMN = re.compile(r"[^./\\][^/\\]*")


def run(
    system_or_make,
    samples: dict,
    t_final: float,
    *,
    n: int | None = None,
    seed: int = 0,
    keys=None,
    metrics: dict | None = None,
    chunk_size: int | None = None,
    store=None,
    progress: bool = True,
    on_chunk: Callable | None = None,
    executor=None,
    study_id: str | None = None,
    devices=None,
    layout: str = "auto",
) -> Study:
    r"""Run a Monte Carlo study and return its `Study`.

    Arguments:
        system_or_make: a `ClosedLoop` (the names of `samples` are its `parameters()`, set per
            run with `replace`), or a function ``make(values) -> ClosedLoop`` of a dict of one
            run's values (then the names are the function's own, unchecked).
        samples: ``{name: sampler or per-run values}``: a `Sampler` (``uniform(0.5, 1.5)``, …,
            drawn `n` times, or a `grid`), or an array of shape `(n, *shape)`.
        t_final: the horizon (s).
        n: the number of runs (None when given values or grids fix it).
        seed: seeds the samplers (per name) and the noise keys (per run).
        keys: one key per run instead (default: run i gets `fold_in(key(seed), i)`).
        metrics: the user's metrics by name (`jaxmrac.sim.metrics`), recorded with `METRICS`.
        chunk_size: runs per compiled call (default `default_chunk_size(n)`: at most 16384,
            the chunks of equal size; resuming a `store`, the size it was written in); with a
            `store`, the unit that is written and resumed.
        store: a folder for the results (zarr through xarray, `open_store`); an existing store
            of the same study resumes, skipping its finished chunks; one of another study is
            refused.
        progress: show a tqdm bar (runs/s, the fraction stopped so far).
        on_chunk: called as ``on_chunk(index, lo, hi)`` after chunk `index` (runs `lo:hi`)
            finished (and was written).
        executor: a Dask `distributed.Client`: each chunk becomes a task that runs the
            compiled runner on a worker (compiled once per worker process) and writes its
            chunk to the `store`, which must be a folder every worker reaches (a shared
            filesystem). A worker that dies loses nothing: its chunk is rescheduled, and a
            chunk is recorded once. (`pip install "jaxmrac[cluster]"`.)
        study_id: a name of your own in the specification (needed with a `store` when `make`
            cannot be pickled, so cannot be told from another function).
        devices, layout: as for `jaxmrac.sim.compile_batch` (on a worker: its devices).

    Returns:
        The `Study` (read back from the store if there is one).
    """
    progress = _validate.flag("progress", progress)
    values, n = draw(system_or_make, samples, n, seed)
    t_final = _validate.number("t_final", t_final, what="the horizon (s)")
    if chunk_size is None and store is not None:  # (resuming: the chunks it was written in)
        from ._store import written_chunk_size

        chunk_size = written_chunk_size(store)
    if chunk_size is None:
        chunk_size = default_chunk_size(n)
    chunk_size = _validate.positive_int("chunk_size", chunk_size)
    chunk_size = min(chunk_size, n)
    user = check_user_metrics(metrics)
    clash = sorted(set(user) & (set(samples) | {"run"}))
    if clash:
        raise ValueError(
            f"metric name(s) {clash} are also the name of a sampled parameter (or of the "
            "study's 'run' coordinate): a study has one column per name; rename the metric"
        )
    names = METRICS + tuple(k for k in user if k not in METRICS)
    for kind, col in [*(("sample", k) for k in samples), *(("metric", k) for k in user)]:
        if not isinstance(col, str) or not _COLUMN.fullmatch(col) or col == "zarr.json":
            raise ValueError(
                f"{kind} name {col!r} cannot name a column of a study (a zarr array of its "
                "store): give a name without '/' or '\\' that does not start with '.'"
            )
    taken = sorted(set(samples) & (set(names) | {"run"}))
    if taken:  # (a make function's names are its own: they may be anything)
        raise ValueError(
            f"sample name(s) {taken} are also the name of a metric (or of the study's 'run' "
            "coordinate): a study has one column per name; rename them in make's values"
        )
    if (
        executor is None
        and jax.process_count() > 1
        and (devices is None or any(d.process_index != jax.process_index() for d in devices))
    ):
        raise ValueError(
            f"run over the devices of several processes is not supported under jax.distributed "
            f"({jax.process_count()} processes): its runner gathers each chunk on one device "
            "and the store has no coordination between processes; give this process' own "
            "devices (devices=jax.local_devices(), a store of its own), or use the Dask engine "
            "(executor=distributed.Client(...), one worker per host)"
        )
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ValueError(
            f"executor must be a Dask distributed.Client (or None: this machine), got {executor!r}"
        )
    if on_chunk is not None and not callable(on_chunk):
        raise ValueError(f"on_chunk must be a function on_chunk(index, lo, hi), got {on_chunk!r}")
    if executor is not None and store is None:
        raise ValueError(
            "executor= needs store= (a folder on a filesystem every worker can reach): the "
            "workers write their chunks there"
        )
    if keys is not None:
        try:
            keys = jnp.asarray(keys)
        except TypeError:
            raise ValueError(
                f"keys must be an array of PRNG keys (jax.random.split(key, n)), got {keys!r}"
            ) from None
        if keys.shape[:1] != (n,):
            raise ValueError(f"keys must hold one key per run ({n}), got shape {keys.shape}")
    if isinstance(system_or_make, ClosedLoop):
        make, shared = _Replace(tuple(samples)), system_or_make
    elif callable(system_or_make):
        make, shared = _Make(system_or_make), None
    else:
        raise ValueError(
            "system_or_make must be a ClosedLoop or a function values -> ClosedLoop, got "
            f"{type(system_or_make).__name__}"
        )
    # the runner checks the horizon, the layout and the metrics against the system (no
    # compilation yet): before a store is created, so that a wrong argument leaves none behind
    runner = BatchRunner(make, t_final, chunk_size, None, False, 1, False, user or None,
                         devices, layout)  # fmt: skip
    first = {k: jnp.asarray(values[k][:1]) for k in samples}
    runner._prepare(shared, first)
    all_metrics = {k: user.get(k, k) for k in names}
    units = _units(system_or_make, runner.probe, samples, names)
    probe = None  # (what make builds for run 0: part of the study's identity in a store)
    if store is not None and not isinstance(system_or_make, ClosedLoop):
        probe = make(shared, _layout.first(first))
    spec = specification(system_or_make, samples, n, seed, t_final, chunk_size, all_metrics,
                         values, keys, study_id, probe)  # fmt: skip
    n_chunks = math.ceil(n / chunk_size)
    if not isinstance(system_or_make, ClosedLoop) and samples:
        # (a ClosedLoop's values were checked by `draw`; what a make function builds from
        # them is checked here, every chunk before any runs: an error names its run)
        for c in range(n_chunks):
            lo, hi = c * chunk_size, min(n, (c + 1) * chunk_size)
            runner._screen(shared, {k: jnp.asarray(values[k][lo:hi]) for k in samples}, lo)
    if keys is None:
        keys = run_keys(seed, n)
    st = None
    if store is not None:
        if spec["system"] is None and study_id is None:
            raise ValueError(
                "this make function cannot be pickled (a lambda or a local function), so a store "
                "cannot tell its study from another's: pass study_id='a name of your own', or "
                "define make at module level (or as a class instance)"
            )
        from ._store import open_store

        # (a new store's arrays are written on a thread while the first chunk compiles)
        st = open_store(store, spec, values, names, units, background=executor is None)
    done = set() if st is None else st.done()
    if executor is not None:
        # (the store's path made absolute, not resolved: every worker reaches the same folder,
        # through the same links)
        job = dict(make=make, shared=shared, t_final=t_final, chunk_size=chunk_size,
                   metrics=user or None, names=names, layout=layout, spec=spec,
                   path=str(st.path.absolute()))  # fmt: skip
        todo = [c for c in range(n_chunks) if c not in done]
        prog = _Progress(progress, n, n - _runs_in(todo, n, chunk_size), on_chunk)
        _run_on(executor, job, values, keys, todo, n, chunk_size, prog)
        return st.read()
    out = {k: np.full(n, np.nan) for k in names}
    prog = _Progress(progress, n, n - _runs_in(set(range(n_chunks)) - done, n, chunk_size),
                     on_chunk)  # fmt: skip
    try:
        for c in range(n_chunks):
            lo, hi = c * chunk_size, min(n, (c + 1) * chunk_size)
            if c in done:
                continue
            params = {k: jnp.asarray(values[k][lo:hi]) for k in samples}
            res = runner._call(shared, params, keys[lo:hi], lo)
            chunk = _metrics_of(res.metrics, names)
            for k in names:
                out[k][lo:hi] = chunk[k]
            if st is not None:
                st.write(c, lo, hi, chunk)
            prog.tick(c, lo, hi, int(np.sum(chunk["status"] != int(Status.ok))))
    except BaseException:
        # (a store still being created is finished first, whatever stopped the study: a rerun
        # on the same folder must not meet a thread still writing it)
        if st is not None:
            st.abandon()
        raise
    prog.close()
    if st is not None:
        return st.read()
    out["status"] = out["status"].astype(np.int32)
    return Study(values, out, spec, units)


def _unit_attrs(units: dict, name: str) -> dict:
    """A variable's attributes: its unit (CF's ``units``) where one is known."""
    return {"units": units[name]} if units.get(name) else {}


def _units(system_or_make, probe, samples, names) -> dict:
    """The units of a study's columns (`ClosedLoop.units`): of the samples and the metrics for
    a `ClosedLoop`; of the built-in metrics only for a make function (its names are its own),
    from `probe`, the shapes of what it builds for run 0. A user's metric has none."""
    builtin = [k for k in names if k in METRICS]
    if isinstance(system_or_make, ClosedLoop):
        known, cols = system_or_make.units(), (*samples, *builtin)
    else:
        known, cols = probe.units(), builtin
    return {k: known[k] for k in cols if known.get(k)}


MAX_CHUNK = 16384


def default_chunk_size(n: int) -> int:
    """Equal chunks of at most `MAX_CHUNK` runs, rounded up to a multiple of 128 (the device
    chunks of two devices): a short last chunk would be padded to a whole one, and computed."""
    k = math.ceil(n / MAX_CHUNK)
    size = math.ceil(n / k)
    return min(n, 128 * math.ceil(size / 128))


def _metrics_of(m, names) -> dict:
    """A chunk's metrics as NumPy arrays (the derived control-rate RMS computed on the host
    where the runs ran on the CPU, with the same rounding: compiling its three eager
    operations per chunk shape took longer than running them; a GPU's float32 division is
    not correctly rounded, so there it stays on the device)."""
    got = {}
    on_cpu = all(d.platform == "cpu" for d in m.sum_du2.devices())
    for k in names:
        if k == "control_rate_rms" and k not in m.extra and on_cpu:
            v = rate_rms(np.asarray(m.sum_du2), np.asarray(m.n_rate), np)
        else:
            v = np.asarray(m[k])
        got[k] = v.astype(np.int32) if k == "status" else v.astype(float)
    return got


def _runs_in(chunks, n, chunk_size) -> int:
    return sum(min(chunk_size, n - c * chunk_size) for c in chunks)


class _Progress:
    """The study's tqdm bar (runs/s, the fraction stopped among this session's runs: a resumed
    study's earlier chunks are not read back) and the user's `on_chunk`."""

    def __init__(self, progress, n, initial, on_chunk):
        self.bar = None
        if progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=n, initial=initial, unit="run", desc="study", smoothing=0.1)
        self.on_chunk = on_chunk
        self.stopped = self.ran = 0

    def tick(self, c, lo, hi, stopped):
        self.stopped += stopped
        self.ran += hi - lo
        if self.bar is not None:
            self.bar.update(hi - lo)
            self.bar.set_postfix(stopped=f"{self.stopped / self.ran:.1%}")
        if self.on_chunk is not None:
            self.on_chunk(c, lo, hi)

    def close(self):
        if self.bar is not None:
            self.bar.close()


@dataclasses.dataclass
class Comparison:
    """What `compare` returns: per arm, the fraction stopped (Wilson interval) and quantiles of
    `metric` over its bounded runs; per pair against the first arm, the runs only one of the two
    stopped and the paired difference of `metric` over the runs bounded in both."""

    metric: str
    arms: dict
    paired: dict

    def __str__(self):
        lines = [f"paired comparison on {self.metric}:"]
        for name, a in self.arms.items():
            lo, hi = a["stopped_ci"]
            lines.append(
                f"  {name:28s} stopped {100 * a['stopped']:6.2f} % [{100 * lo:.2f}, "
                f"{100 * hi:.2f}]  median {a['median']:.4g}  q95 {a['q95']:.4g}"
            )
        for name, p in self.paired.items():
            lines.append(
                f"  {name}: only it stopped {p['only_this_stopped']}, only the reference "
                f"{p['only_reference_stopped']}; median paired difference "
                f"{p['median_difference']:.4g} over {p['both_bounded']} runs bounded in both"
            )
        return "\n".join(lines)


def compare(arms: dict, metric: str = "ise") -> Comparison:
    """Compare arms (e.g. nominal, delay-line adaptive, a baseline) run on the **same**
    samples and keys (same names, values, seed): run i of every arm saw the same uncertainty
    and noise, so differences are paired. The first arm is the reference."""
    if not isinstance(arms, dict) or len(arms) < 2:
        raise ValueError("compare needs a dict of at least two arms {name: Study}")
    bad = [k for k, s in arms.items() if not isinstance(s, Study)]
    if bad:
        raise ValueError(f"arms {bad} are not a jaxmrac.montecarlo.Study (what run returns)")
    names = list(arms)
    ref = arms[names[0]]
    if metric == "status":  # (a code per cause, not a quantity: differences mean nothing)
        raise ValueError(
            "metric='status' is a cause code, not a quantity to compare: every Comparison "
            "already gives each arm's stopped fraction and the runs only one arm stopped; "
            "give a metric such as 'ise'"
        )
    if metric not in ref.metrics:
        raise ValueError(f"metric {metric!r} is not in arm {names[0]!r}: {sorted(ref.metrics)}")
    for k in names:
        if not arms[k].complete:
            s = arms[k]
            raise ValueError(
                f"arm {k!r} is a partial store ({int(np.sum(~s.ran))} of {s.n} runs not run "
                "yet): rerun its study on the same store to finish it before comparing"
            )
    for k in names[1:]:
        s = arms[k]
        differ = [what for what, same in (
            ("n", s.n == ref.n),
            ("seed", s.settings.get("seed") == ref.settings.get("seed")),
            ("keys", s.settings.get("keys") == ref.settings.get("keys")),
            ("t_final", s.settings.get("t_final") == ref.settings.get("t_final")),
            ("sampled names", set(s.samples) == set(ref.samples)),
        ) if not same]  # fmt: skip
        if not differ and not all(
            np.array_equal(s.samples[v], ref.samples[v]) for v in ref.samples
        ):
            differ = ["sampled values"]
        if differ:
            raise ValueError(
                f"arm {k!r} was not run on the same samples, seed (or keys) and horizon as "
                f"{names[0]!r} (it differs in its {', '.join(differ)}): a paired comparison "
                "needs them"
            )
        if metric not in s.metrics:
            raise ValueError(f"metric {metric!r} is not in arm {k!r}: {sorted(s.metrics)}")
    out, paired = {}, {}
    for k in names:
        s = arms[k]
        n_stop = int(np.sum(~s.bounded))
        v = np.asarray(s.metrics[metric], dtype=float)[s.bounded]
        out[k] = dict(
            stopped=n_stop / s.n, stopped_ci=wilson(n_stop, s.n),
            median=float(np.median(v)) if v.size else float("nan"),
            q95=quantile(v, 0.95),
        )  # fmt: skip
    for k in names[1:]:
        s = arms[k]
        both = s.bounded & ref.bounded
        d = np.asarray(s.metrics[metric])[both] - np.asarray(ref.metrics[metric])[both]
        paired[k] = dict(
            only_this_stopped=int(np.sum(~s.bounded & ref.bounded)),
            only_reference_stopped=int(np.sum(s.bounded & ~ref.bounded)),
            both_bounded=int(np.sum(both)),
            median_difference=float(np.median(d)) if d.size else float("nan"),
        )
    return Comparison(metric, out, paired)


# --------------------------------------------------------------------------------------------
# the Dask engine: one task per chunk
# --------------------------------------------------------------------------------------------

_WORKER_RUNNERS: dict = {}


def _run_on(client, job, values, keys, todo, n, chunk_size, prog):
    """Submit one task per chunk of `todo` to a `distributed.Client` and wait for them."""
    import cloudpickle  # (a dependency of distributed) pickles lambdas and local functions too
    from distributed import as_completed

    x64 = bool(jax.config.jax_enable_x64)
    blob = cloudpickle.dumps(job)
    token = hashlib.sha256(blob + bytes([x64])).hexdigest()[:16]  # (a runner per precision)
    keys = jnp.asarray(keys)
    typed = jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)
    key_data = np.asarray(jax.random.key_data(keys) if typed else keys)
    futures = []
    for c in todo:
        lo, hi = c * chunk_size, min(n, (c + 1) * chunk_size)
        chunk_vals = {k: v[lo:hi] for k, v in values.items()}
        futures.append(client.submit(_chunk_task, x64, token, blob, c, lo, hi, chunk_vals,
                                     key_data[lo:hi], typed, pure=False, retries=3,
                                     key=f"jaxmrac-{token}-chunk-{c}"))  # fmt: skip
    try:
        for fut in as_completed(futures):
            prog.tick(*fut.result())
    except BaseException:
        client.cancel(futures)  # a chunk failed for good: stop the others
        raise
    prog.close()


def _chunk_task(x64, token, blob, c, lo, hi, chunk_vals, key_data, typed):
    """On a worker: run chunk `c` with this process's compiled runner, write it to the store
    and record it. Returns `(c, lo, hi, number stopped)`."""
    import pickle

    # the client's precision, both ways: a worker that ran a float64 study before runs a
    # float32 one in float32
    if bool(jax.config.jax_enable_x64) != x64:
        jax.config.update("jax_enable_x64", x64)
    job = _WORKER_RUNNERS.get(token)
    if job is None:
        job = pickle.loads(blob)
        job["runner"] = BatchRunner(job["make"], job["t_final"], job["chunk_size"], None, False,
                                    1, False, job["metrics"], None, job["layout"])  # fmt: skip
        _WORKER_RUNNERS[token] = job
    from pathlib import Path

    from ._store import Store

    params = {k: jnp.asarray(v) for k, v in chunk_vals.items()}
    keys = jnp.asarray(key_data)
    keys = jax.random.wrap_key_data(keys) if typed else keys
    res = job["runner"]._call(job["shared"], params, keys, lo)
    chunk = _metrics_of(res.metrics, job["names"])
    Store(Path(job["path"]), job["spec"]).write(c, lo, hi, chunk)
    return c, lo, hi, int(np.sum(chunk["status"] != int(Status.ok)))
