"""One checker for the ranges of numbers given to jaxmrac (gains, time constants, PSDs, Λ).

Values are checked where they are concrete; under a transform (`jit`, `vmap`, `grad`) they are
tracers and the check is skipped: the simulation then flags and freezes what goes wrong.
"""

from __future__ import annotations

import contextlib
import contextvars
import numbers

import numpy as np

#: the ranges `check` knows, as (test, words for the message)
RANGES = {
    "positive": (lambda v: v > 0, "> 0"),
    "nonnegative": (lambda v: v >= 0, ">= 0"),
    "real": (lambda v: np.ones_like(v, dtype=bool), "real"),
}


#: False inside `unchecked()`
_CHECKING = contextvars.ContextVar("jaxmrac_checking", default=True)


@contextlib.contextmanager
def unchecked():
    """Skip the value checks of `check` (and `ClosedLoop.replace`'s plant check) inside:
    for a batch's probe, built from its first run's concrete values, whose runs are all
    checked alike afterwards (named by run, NaN left to the screen)."""
    token = _CHECKING.set(False)
    try:
        yield
    finally:
        _CHECKING.reset(token)


def checking() -> bool:
    """Whether value checks are on (`unchecked`)."""
    return _CHECKING.get()


def concrete(x) -> np.ndarray | None:
    """`x` as a float64 NumPy array, or None if it is a tracer (or not numeric)."""
    try:
        return np.asarray(x, dtype=np.float64)
    except Exception:  # a tracer, or something that is not a number
        return None


def check(name: str, x, range_: str = "positive", *, finite: bool = True, what: str = ""):
    """Raise a `ValueError` naming `name` if a concrete `x` (scalar or array) is out of range.

    Arguments:
        name: the argument's name, as the user wrote it.
        x: the value (a tracer is not checked).
        range_: ``"positive"`` (> 0), ``"nonnegative"`` (>= 0) or ``"real"``.
        finite: also require every entry to be finite (``mu = inf`` switches a term off, so
            some arguments allow it).
        what: what the number is, for the message (e.g. "the filter time constant of (3.2)").

    Returns:
        `x` as a NumPy array, or None for a tracer.
    """
    v = concrete(x)
    if v is None or not _CHECKING.get():
        return v
    test, words = RANGES[range_]
    ok = test(v) & (np.isfinite(v) if finite else ~np.isnan(v))
    if not np.all(ok):
        need = ("a finite number " if finite else "a number ") + words
        if range_ == "real":
            need = "finite" if finite else "not NaN"
        extra = f" ({what})" if what else ""
        if v.size <= SHOW_ALL:
            got = repr(v.item() if v.ndim == 0 else v.tolist())
        else:  # (a study's 10^5 sampled values: say how many and which, not all of them)
            bad = np.argwhere(~ok)
            first = ", ".join(f"[{', '.join(map(str, i))}] = {v[tuple(i)].item()!r}"
                              for i in bad[:SHOW_BAD])  # fmt: skip
            more = ", ..." if len(bad) > SHOW_BAD else ""
            got = f"{len(bad)} of {v.size} entries that are not (shape {v.shape}): {first}{more}"
        raise ValueError(f"{name} must be {need}{extra}, got {got}")
    return v


#: arrays up to this size are printed whole in an error; of larger ones, the first `SHOW_BAD`
#: entries out of range (with their indices)
SHOW_ALL = 16
SHOW_BAD = 5


def number(name: str, x, range_: str = "positive", *, finite: bool = True, what: str = ""):
    """`x` as a Python float, checked as by `check` (and required to be a concrete scalar; a
    string or a bool is not a number here, though `float()` would take it)."""
    if isinstance(x, (str, bytes, bool, np.bool_)):
        extra = f" ({what})" if what else ""
        raise ValueError(f"{name} must be a real number{extra}, got {x!r}")
    try:
        v = to_float(x)
    except (TypeError, ValueError):
        extra = f" ({what})" if what else ""
        raise ValueError(f"{name} must be a real number{extra}, got {x!r}") from None
    check(name, v, range_, finite=finite, what=what)
    return v


def finite_array(name: str, x, *, inf_ok: bool = False) -> np.ndarray:
    """`x` as a finite float64 array (a number or an array of numbers), or an error naming
    `name`: strings and bools are refused, though NumPy would read them as numbers. With
    `inf_ok`, only NaN is refused (``mu = inf`` switches the μ-term off)."""
    a = None
    if not isinstance(x, (str, bytes, bool, np.bool_)):
        try:
            a = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            pass
    if a is None:
        raise ValueError(f"{name} must be a number or an array of numbers, got {x!r}")
    if np.asarray(x).dtype == bool:
        raise ValueError(f"{name} must hold numbers, not booleans, got {x!r}")
    if not np.all(~np.isnan(a) if inf_ok else np.isfinite(a)):
        need = "must not be NaN" if inf_ok else "must be finite"
        raise ValueError(f"{name} {need}, got {x!r}")
    return a


def integer(name: str, value, minimum: int = 1) -> int:
    """`value` as a Python int >= `minimum` (NumPy integers accepted), or a clear error."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        need = {1: "a positive int", 0: "a non-negative int"}.get(minimum, f"an int >= {minimum}")
        raise ValueError(f"{name} must be {need}, got {value!r}")
    return int(value)


#: the finest resolution of a saved figure: a 6.5 × 4.5 in figure at 2400 dpi is
#: 15600 × 10800 pixels (0.7 GB of RGBA); beyond it matplotlib runs out of memory or past its
#: 2**16-pixel limit, after the figure's work is done
MAX_DPI = 2400


def numeric(name: str, x, what: str = "numbers", complex_ok: bool = False) -> np.ndarray:
    """`x` as a NumPy array of numbers, or a `ValueError` naming it: strings, bytes, bools,
    None and other objects are refused (NumPy would read ``"1"`` or ``True`` as 1.0), and so
    are complex numbers unless `complex_ok`."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError):  # (ragged lists and the like)
        a = None
    if a is None or not (a.dtype.kind in ("iufc" if complex_ok else "iuf") or _ml_float(a.dtype)):
        raise ValueError(f"{name} must be {what}, got {x!r}")
    return a


def _ml_float(dtype) -> bool:
    """Whether `dtype` is one of JAX's extra floats (bfloat16, float8_*: NumPy kind 'V')."""
    if dtype.kind != "V":
        return False
    import jax.numpy as jnp

    return bool(jnp.issubdtype(dtype, jnp.floating))


def as_float(x):
    """A converter for static float fields: a concrete NumPy or JAX scalar becomes a Python
    float (a static field holding an array breaks a trace); anything else is left for the
    field's check to reject."""
    if isinstance(x, (bool, str)) or np.ndim(x) != 0:
        return x
    try:
        return to_float(x)
    except (TypeError, ValueError):  # (a tracer, an object)
        return x


def to_float(x) -> float:
    """`float(x)`, but a concrete float16/float32 scalar is read as the shortest decimal that
    rounds to it, the number its writer typed: ``np.float32(0.001)`` is 0.001, not
    0.0010000000474974513 (which is no whole divisor of a 0.15 s delay or a 10 s horizon).
    Raises `TypeError`/`ValueError` as `float` does (a tracer, a string)."""
    dtype = getattr(x, "dtype", None)
    if dtype is not None and dtype in (np.float16, np.float32) and np.ndim(x) == 0:
        try:
            a = np.asarray(x)  # (a tracer raises here)
        except Exception as err:
            raise TypeError(f"not a concrete number: {x!r}") from err
        return float(np.format_float_scientific(a[()], unique=True))
    return float(x)


def flag(name: str, value) -> bool:
    """`value` as a Python bool (NumPy's accepted), or a clear error: a string such as
    ``"no"`` would otherwise count as true."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def positive_int(name: str, value) -> int:
    """`value` as a Python int >= 1 (NumPy integers accepted), or a clear error."""
    return integer(name, value, 1)


def as_int(value):
    """A converter for static int fields: NumPy integers become Python ints (anything else is
    left for the field's check to reject)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    return value


def floating(x):
    """`x` as a JAX array of a floating dtype (the default float for ints and lists), keeping
    a floating input's precision: a converter for the matrices of the control components.
    A concrete input is converted by NumPy and placed (`_host`), compiling nothing."""
    import jax.numpy as jnp

    a = _host(x, keep_float=True)
    if a is not None:
        return a
    a = jnp.asarray(x)
    return a if jnp.issubdtype(a.dtype, jnp.floating) else a.astype(float)


def float_array(x, ndmin: int = 0):
    """`x` as a JAX array of the default float dtype with at least `ndmin` axes (prepended),
    as ``jnp.atleast_1d(jnp.asarray(x, dtype=float))`` gives for ``ndmin=1``. A concrete
    input (a number, a list, a NumPy array) is converted by NumPy and placed with
    `jax.device_put`: the `jnp` route compiles a small copy or conversion per shape the first
    time in a process (a few ms each, 35 of them in a figure's start-up)."""
    import jax.numpy as jnp

    a = _host(x, ndmin=ndmin)
    if a is not None:
        return a
    a = jnp.asarray(x, dtype=float)
    return a.reshape((1,) * (ndmin - a.ndim) + a.shape) if a.ndim < ndmin else a


def _host(x, ndmin: int = 0, keep_float: bool = False):
    """`x` converted on the host and placed, or None where that does not apply (a JAX array
    or a tracer, which `jnp` converts without a copy where the dtype is right, or something
    NumPy does not read as numbers: the caller's `jnp` route raises its usual error)."""
    import jax

    if isinstance(x, jax.Array) or isinstance(x, (str, bytes)):
        return None
    try:
        a = np.array(x, ndmin=ndmin)
    except Exception:  # (a list holding tracers, ragged lists, ...)
        return None
    if a.dtype.kind not in "biuf" and not _ml_float(a.dtype):
        return None
    float_ = jax.dtypes.canonicalize_dtype(np.dtype(float))
    if not (keep_float and (a.dtype.kind == "f" or _ml_float(a.dtype))):
        a = a.astype(float_)
    return jax.device_put(a)


def floating_or_none(x):
    return None if x is None else floating(x)
