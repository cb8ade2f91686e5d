"""Traced programs kept on disk (`jax.export`), so that a process that runs a figure it ran
before skips tracing and lowering as the compilation cache lets it skip compiling.

JAX's persistent compilation cache (`jaxmrac.enable_compilation_cache`) keys a program by its
lowered module, so every process still traces and lowers each program before it can look it
up: for ``jaxmrac reproduce --figure 9`` about 1.1 s of a warm run's 3.5 s
(`docs/performance.md`). Here the program of a top-level `simulate` or `simulate_batch` call is
exported once (`jax.export.export`: traced and lowered to StableHLO), serialised to a file
named by a key, and later calls with the same key deserialise it and call it: XLA then compiles
the same module (or loads it from the compilation cache).

The key must change whenever the traced program could. It is a SHA-256 of:

- every source file of the installed jaxmrac package, and the versions of Python, jax,
  jaxlib, numpy, scipy, equinox and ml_dtypes;
- the JAX settings that change a trace (``jax_enable_x64``, the default matmul precision, dtype
  and rank promotion, the PRNG implementation), ``XLA_FLAGS``, the devices and the compiler
  options of the call;
- the static part of the call, described all the way down: tree structures with their node
  types and auxiliary data, the values of every array closed over (a base system a `make`
  function captures), functions by their code, constants and closures;
- the shape, dtype and weak type of every traced argument.

Anything it cannot describe for certain makes the call uncached (the normal path): a node type,
a function or an object from outside jaxmrac, jax, numpy and equinox (a user's plant or `make`
function), a tracer, an argument spread over several devices other than by a `NamedSharding`
(a batch placed on its mesh is described by the mesh's devices and the partition). So the
cache is for jaxmrac's own
programs, which is what the command line runs; it is off unless `enable` is called (the
command line does, beside the compilation cache; ``JAXMRAC_NO_CACHE=1`` switches both off).
A file is what `jax.export` serialises (a flatbuffer around the StableHLO bytecode of the
program and its argument and result structure): no pickles, and nothing runs on loading but
the program itself when it is called. A file that does not deserialise, or holds a program
for other arguments, is exported again; a program that loads but fails to run is left aside
for this process (the normal path runs instead). `MISSES` says why recent calls were not
cached. Measured in `docs/performance.md` (session 16): a warm ``reproduce --figure 9`` 3.8–3.9
s → 2.6–3.0 s (the first run about 0.6 s slower: it exports), a warm ``reproduce --all`` 75 s
against 253 s for the first run, every claim equal to a run without any cache.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import hashlib
import os
import sys
import tempfile
import types
from pathlib import Path

import numpy as np

#: where programs go (None: the cache is off)
_FOLDER: Path | None = None

#: programs already deserialised (or exported) in this process, by key
_LOADED: dict = {}

#: modules whose objects may be described by name: jaxmrac's own (its sources are in the key)
#: and the libraries whose versions are
_OURS = ("jaxmrac",)
_LIBRARIES = ("jax", "jaxlib", "numpy", "equinox", "builtins", "collections", "math", "operator")

_VERSION = "jaxmrac-program/1"


class Unkeyable(Exception):
    """Something in a call that the key cannot describe for certain: the call is not cached."""


def enable(folder: str | os.PathLike) -> Path:
    """Keep exported programs in `folder` (created if needed) from now on in this process."""
    global _FOLDER
    path = Path(folder).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    _register_serialisations()
    _FOLDER = path
    return path


@contextlib.contextmanager
def using(folder: str | os.PathLike):
    """`enable` for the duration of a ``with`` block, then the previous state again (the
    command line's reproduction: a `main()` called from Python leaves its process as it was).
    A folder that cannot be created leaves the cache off."""
    global _FOLDER
    before = _FOLDER
    try:
        enable(folder)
    except OSError:
        pass
    try:
        yield
    finally:
        _FOLDER = before
        if before is None:
            _LOADED.clear()


def disable() -> None:
    """Stop using the program cache in this process (the files stay)."""
    global _FOLDER
    _FOLDER = None
    _LOADED.clear()


def enabled() -> bool:
    """Whether `enable` was called (and not `disable`) in this process."""
    return _FOLDER is not None


def call(name: str, fn, static, dynamic: tuple, compiler_options=None):
    """``fn(static, *dynamic)`` through the program cache, or `NotImplemented` where the cache
    is off or the call cannot be keyed (then the caller runs its normal path).

    `fn` must be pure in `dynamic` (arrays and None, traced) given `static` (everything else);
    `compiler_options` are those of the caller's own `jax.jit` (the exported module is
    compiled with them)."""
    import jax

    folder = _FOLDER  # (read once: another thread may leave `using` meanwhile)
    if folder is None:
        return NotImplemented
    # the traced arguments as a flat list (their structure, which may hold jaxmrac's module
    # types, goes into the key and into the exported function, not into the serialised file)
    leaves, in_tree = jax.tree_util.tree_flatten(dynamic)
    try:
        key = _key(name, (static, in_tree), leaves, compiler_options)
    except Unkeyable as why:
        _note(f"{name}: not cached ({why})")
        return NotImplemented
    run = _LOADED.get(key)
    if run is None:

        def flat(*xs):
            return fn(static, *jax.tree_util.tree_unflatten(in_tree, xs))

        run = _load_or_export(folder, key, flat, leaves, compiler_options)
        if run is None:
            return NotImplemented
        try:
            out = run(*leaves)
        except Exception as err:  # (a program that loads but will not run here: as usual)
            _note(f"{name}: not run from the cache ({type(err).__name__}: {err})")
            return NotImplemented
        _LOADED[key] = run
        return out
    return run(*leaves)


def _load_or_export(folder, key, flat, leaves, compiler_options):
    import jax
    from jax import export

    path = folder / f"{key}.jaxexport"
    exported = None
    try:
        if path.is_file():
            exported = export.deserialize(bytearray(path.read_bytes()))
            want = [(tuple(x.shape), str(x.dtype)) for x in leaves]  # (str: also PRNG keys)
            if [(tuple(a.shape), str(a.dtype)) for a in exported.in_avals] != want:
                exported = None  # (not this call's program after all)
    except Exception:  # (a damaged or foreign file, an unreadable folder: exported again)
        exported = None
    if exported is None:
        try:
            exported = export.export(jax.jit(flat))(*leaves)
            blob = exported.serialize()
        except Exception as err:  # (a program export does not take, e.g. a host callback)
            _note(f"not exported ({type(err).__name__}: {err})")
            return None
        _write(path, blob)
    return jax.jit(exported.call, compiler_options=compiler_options)


#: why recent calls were not cached (the last few; for tests and for the curious)
MISSES: list = []


def _note(why: str) -> None:
    MISSES.append(why)
    del MISSES[:-20]


def _write(path: Path, blob) -> None:
    """Atomically (a temporary file renamed): a reader sees a whole file or none."""
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(bytes(blob))
        os.chmod(tmp, 0o644)  # (as the compilation cache's files: readable by other users)
        os.replace(tmp, path)
    except OSError:  # (a full or read-only disk: the program still runs, uncached)
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


# --------------------------------------------------------------------------------- the key


def _key(name, static, dynamic, compiler_options) -> str:
    import jax

    h = hashlib.sha256()
    for part in (_VERSION, name, _environment()):
        h.update(part.encode())
        h.update(b"\0")
    _describe(compiler_options or {}, h)
    _describe(static, h)
    for x in dynamic:
        if not isinstance(x, (jax.Array, np.ndarray)) or isinstance(x, jax.core.Tracer):
            raise Unkeyable(type(x).__name__)
        sharding = getattr(x, "sharding", None)
        if sharding is not None and len(sharding.device_set) != 1:
            # (a batch placed on a mesh, `BatchRunner._placed`: the exported program keeps
            # the shardings its trace saw; other shardings are not described for certain)
            if type(sharding) is not jax.sharding.NamedSharding:
                raise Unkeyable(f"an argument on several devices by {type(sharding).__name__}")
            if not sharding.is_fully_addressable:
                raise Unkeyable("an argument on the devices of several processes")
            _describe(sharding.mesh, h)
            h.update(f"sharded {sharding.spec!r} {sharding.memory_kind!r};".encode())
        aval = jax.typeof(x) if isinstance(x, jax.Array) else None
        weak = bool(getattr(aval, "weak_type", False))
        h.update(f"arg {x.dtype} {tuple(x.shape)} {weak};".encode())
    return h.hexdigest()


@functools.cache
def _sources() -> str:
    """A hash of every source file of the jaxmrac package as installed."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _environment() -> str:
    import importlib.metadata as md

    import jax

    versions = []
    for dist in ("jax", "jaxlib", "numpy", "scipy", "equinox", "ml_dtypes"):
        try:
            versions.append(f"{dist}={md.version(dist)}")
        except md.PackageNotFoundError:
            versions.append(f"{dist}=-")
    settings = [
        f"{k}={getattr(jax.config, k, None)!r}"
        for k in (
            "jax_enable_x64",
            "jax_default_matmul_precision",
            "jax_numpy_dtype_promotion",
            "jax_numpy_rank_promotion",
            "jax_default_prng_impl",
            "jax_threefry_partitionable",
            "jax_random_seed_offset",
            "jax_legacy_prng_key",
            "jax_enable_custom_prng",
            "jax_debug_key_reuse",
            "jax_dynamic_shapes",
            "jax_softmax_custom_jvp",
            "jax_enable_checks",
            "jax_debug_nans",
            "jax_debug_infs",
            "jax_disable_jit",
        )  # fmt: skip
    ]
    devices = [f"{d.platform}:{d.device_kind}:{d.id}" for d in jax.devices()]
    return "|".join([_sources(), sys.version, *versions, *settings,
                     os.environ.get("XLA_FLAGS", ""), *devices])  # fmt: skip


def _module_of(obj) -> str:
    return getattr(obj, "__module__", None) or ""


def _allowed(module: str) -> bool:
    top = module.split(".", 1)[0]
    return top in _OURS or top in _LIBRARIES


def _describe(obj, h, depth: int = 0) -> None:
    """Feed a full description of `obj` to the hash `h`, or raise `Unkeyable`."""
    import jax

    if depth > 200:
        raise Unkeyable("too deep")
    put = lambda s: h.update(s.encode() + b";")  # noqa: E731
    d = depth + 1
    # (exact types throughout: a subclass may change what the trace does with its value)
    if obj is None or type(obj) in (bool, int, float, complex, str, bytes):
        put(f"{type(obj).__name__}:{obj!r}")
    elif isinstance(obj, enum.Enum):
        _describe_type(type(obj), h)
        put(obj.name)
    elif isinstance(obj, (tuple, list)) and type(obj) in (tuple, list):
        put(f"{type(obj).__name__}[{len(obj)}]")
        for x in obj:
            _describe(x, h, d)
    elif type(obj) in (set, frozenset):  # (a set literal in a function's constants)
        put(f"{type(obj).__name__}[{len(obj)}]")
        for x in sorted(obj, key=repr):
            _describe(x, h, d)
    elif obj is Ellipsis or isinstance(obj, slice):
        put(repr(obj))
    elif isinstance(obj, dict) and type(obj) is dict:
        put(f"dict[{len(obj)}]")
        for k, v in obj.items():
            _describe(k, h, d)
            _describe(v, h, d)
    elif isinstance(obj, jax.tree_util.PyTreeDef):
        _describe_treedef(obj, h, d)
    elif isinstance(obj, jax.core.Tracer):
        raise Unkeyable("a tracer")
    elif isinstance(obj, jax.Array) and jax.dtypes.issubdtype(obj.dtype, jax.dtypes.prng_key):
        put(f"key {obj.dtype} {obj.shape}")
        _describe_array(np.asarray(jax.random.key_data(obj)), h)
    elif isinstance(obj, (jax.Array, np.generic)) or type(obj) is np.ndarray:
        weak = (
            bool(getattr(jax.typeof(obj), "weak_type", False))
            if isinstance(obj, jax.Array)
            else False
        )
        put(f"weak={weak}")
        _describe_array(np.asarray(obj), h)
    elif type(obj).__module__ == "numpy.dtypes" or type(obj) is np.dtype:
        put(f"dtype:{obj.str}")
    elif isinstance(obj, type):
        _describe_type(obj, h)
    elif type(obj) is jax.sharding.Mesh:
        # (its devices in order, by platform and id: the devices of the environment are in
        # the key, with their kinds; the axis types decide how shard_map traces)
        put(f"mesh {obj.axis_names} {obj.devices.shape} {getattr(obj, 'axis_types', None)!r} "
            f"{[(x.platform, x.id) for x in obj.devices.flat]}")  # fmt: skip
    elif type(obj) is functools.partial:
        put("partial")
        _describe(obj.func, h, d)
        _describe(obj.args, h, d)
        _describe(dict(obj.keywords), h, d)
    elif type(obj) is types.FunctionType:
        _describe_function(obj, h, d)
    elif type(obj) is types.CodeType:
        _describe_code(obj, h, d)
    elif _jitted(obj):  # (jax.jit / equinox's filter_jit of a function: by that function)
        put(f"wrapped {type(obj).__module__}.{type(obj).__qualname__}")
        _describe(obj.__wrapped__, h, d)
    elif type(obj) in (types.BuiltinFunctionType, np.ufunc):
        mod = _module_of(obj)
        owner = getattr(obj, "__self__", None)
        if not _allowed(mod) or not (owner is None or isinstance(owner, types.ModuleType)):
            raise Unkeyable(f"a builtin of {mod or 'unknown origin'} bound to {type(owner)}")
        put(f"builtin {mod}.{getattr(obj, '__qualname__', getattr(obj, '__name__', ''))}")
    else:
        _describe_object(obj, h, d)


def _jitted(obj) -> bool:
    """A function wrapped by jax's or equinox's jit (its wrapper type theirs, its wrapped a
    plain function): the trace is the wrapped function's."""
    top = (type(obj).__module__ or "").split(".", 1)[0]
    wrapped = getattr(obj, "__wrapped__", None)
    return top in ("jax", "jaxlib", "equinox") and type(wrapped) is types.FunctionType


def _describe_array(a: np.ndarray, h) -> None:
    a = np.ascontiguousarray(a)
    if a.dtype.hasobject:
        raise Unkeyable("an object array")
    h.update(f"array {a.dtype.str} {a.shape};".encode())
    h.update(hashlib.sha256(a.tobytes()).digest())


def _describe_type(t: type, h) -> None:
    mod = _module_of(t)
    if not _allowed(mod) or "<locals>" in t.__qualname__:
        raise Unkeyable(f"type {mod}.{t.__qualname__}")
    h.update(f"type {mod}.{t.__qualname__};".encode())


def _describe_treedef(td, h, depth) -> None:
    h.update(f"treedef {td.num_leaves} {td.num_nodes};".encode())
    if td.num_nodes == 1 and td.num_leaves == 1:
        h.update(b"leaf;")
        return
    data = td.node_data()
    if data is None:
        h.update(b"none;")
        return
    kind, aux = data
    _describe_type(kind, h)
    _describe(aux, h, depth)
    for child in td.children():
        _describe_treedef(child, h, depth + 1)


def _describe_function(f, h, depth) -> None:
    mod = _module_of(f)
    top = mod.split(".", 1)[0]
    if top not in _OURS:
        if _allowed(mod) and "<" not in f.__qualname__:  # (a library's function, by name)
            h.update(f"function {mod}.{f.__qualname__};".encode())
            return
        raise Unkeyable(f"function {mod}.{f.__qualname__}")
    h.update(f"function {mod}.{f.__qualname__};".encode())
    _describe_code(f.__code__, h, depth)
    _describe(f.__defaults__, h, depth)
    _describe(dict(f.__kwdefaults__ or {}), h, depth)
    for cell in f.__closure__ or ():
        try:
            value = cell.cell_contents
        except ValueError:  # (an empty cell)
            value = None
        _describe(value, h, depth)


def _describe_code(code, h, depth) -> None:
    h.update(f"code {len(code.co_code)};".encode())
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames, code.co_argcount,
                   code.co_kwonlyargcount, code.co_flags)).encode())  # fmt: skip
    for c in code.co_consts:
        _describe(c, h, depth)


def _describe_object(obj, h, depth) -> None:
    """An instance of a jaxmrac (or equinox) class: an equinox module by its flattening, a
    dataclass by its fields, an equinox sentinel by its type."""
    import equinox as eqx
    import jax

    _describe_type(type(obj), h)
    if isinstance(obj, eqx.Module):
        leaves, td = jax.tree_util.tree_flatten(obj)
        _describe_treedef(td, h, depth)
        for x in leaves:
            _describe(x, h, depth)
    elif dataclasses.is_dataclass(obj):  # (of jaxmrac's: its type passed above)
        for f in dataclasses.fields(obj):
            h.update(f.name.encode())
            if not hasattr(obj, f.name):
                raise Unkeyable(f"a field {f.name} not set")
            _describe(getattr(obj, f.name), h, depth)
    elif _module_of(type(obj)).startswith("equinox") and not getattr(obj, "__dict__", True):
        pass  # (a sentinel such as equinox's MISSING in a module's auxiliary data)
    else:
        raise Unkeyable(f"an object of {type(obj).__qualname__}")


# ------------------------------------------------- serialising the results' tree structure


@functools.cache
def _register_serialisations() -> None:
    """`jax.export` serialises an exported program's result structure; the node types in a
    `SimulationResult` must be registered for it (their auxiliary data is a constant: no
    static fields)."""
    import jax
    from jax import export

    from .sim import _simulate
    from .sim import metrics as _metrics
    from .sim.signals import Signals

    export.register_namedtuple_serialization(Signals, serialized_name="jaxmrac.Signals")
    for cls in (_simulate.SimulationResult, _metrics.Metrics):
        aux = _constant_aux(cls)
        export.register_pytree_node_serialization(
            cls,
            serialized_name=f"jaxmrac.{cls.__name__}",
            serialize_auxdata=functools.partial(_serialise_aux, aux, cls),
            deserialize_auxdata=lambda _b, aux=aux: aux,
        )
    del jax


def _constant_aux(cls):
    """The auxiliary data of every instance of an equinox module without static fields."""
    import jax

    fields = [f.name for f in dataclasses.fields(cls)]
    obj = cls(**{k: None for k in fields})
    return jax.tree_util.tree_structure(obj).node_data()[1]


def _serialise_aux(aux, cls, got) -> bytes:
    if got != aux:
        raise ValueError(f"{cls.__name__} with static data cannot be serialised")
    return b""
