"""Helpers shared by the tests (as diffrax's `test/helpers.py`): strict tree comparisons and the
small systems several modules build."""

from __future__ import annotations

import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxmrac as jm

#: a short horizon: long enough for the adaptive law to act, short to compile and run
T_SHORT = 2.0


def assert_trees_close(a, b, rtol=1e-12, atol=1e-12):
    """Same structure, same shapes and dtypes (no silent broadcasting), values close."""
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.shape(x) == np.shape(y) and jnp.result_type(x) == jnp.result_type(y), (
            np.shape(x),
            np.shape(y),
        )
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def assert_trees_equal(a, b):
    """Bitwise equal trees (NaN equals NaN)."""
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.shape(x) == np.shape(y) and jnp.result_type(x) == jnp.result_type(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


class LinearPlant(jm.plants.AbstractPlant):
    """$\\dot s = A s + B u$, $y = y_r = s_0$ (a user-written plant; not batch-trailing: `@`)."""

    A: jax.Array
    B: jax.Array
    n_state: ClassVar[int] = 2
    n_x: ClassVar[int] = 2
    n_y: ClassVar[int] = 1
    n_u: ClassVar[int] = 1

    def vector_field(self, t, s, u):
        return self.A @ s + self.B @ u

    def output(self, s):
        return s[:1]

    def regulated_output(self, s):
        return s[:1]

    def modeled_state(self, s):
        return s


@functools.cache
def _scenario(name, items):
    return getattr(jm.scenarios, name)(**dict(items))


def spacecraft(chapter=2, **kw):
    """`jm.scenarios.spacecraft`, built once per set of arguments (design and μ̄ run once)."""
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()}
    return _scenario("spacecraft", tuple(sorted(dict(chapter=chapter, **kw).items())))


def wing_rock(**kw):
    """`jm.scenarios.wing_rock`, built once per set of arguments."""
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()}
    return _scenario("wing_rock", tuple(sorted(kw.items())))


#: the first bytes of each figure format (`jaxmrac.figures.FORMATS`)
FIGURE_MAGIC = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}


def assert_every_format(paths, min_bytes: int = 10_000):
    """Each figure of `paths` (a report's, written under ``save_options(FORMATS)``) exists in
    every format, as a file of that format."""
    from pathlib import Path

    assert paths
    for p in map(Path, paths):
        for fmt, magic in FIGURE_MAGIC.items():
            q = p.with_suffix("." + fmt)
            assert q.exists() and q.stat().st_size > min_bytes, q
            assert q.read_bytes().startswith(magic), q


def loop_copies(hlo: str) -> list[str]:
    """The result shapes of the `copy` instructions in the bodies of the while loops of an
    optimised HLO module (`jax.jit(f).lower(...).compile().as_text()`); raises if it has no
    while loop, so that an empty list means something."""
    import re

    bodies = set(re.findall(r"while\(.*?body=%?([\w.\-]+)", hlo))
    if not bodies:
        raise AssertionError("no while loop in the HLO module")
    out = []
    for comp in re.split(r"\n(?=\S)", hlo):
        m = re.match(r"%?([\w.\-]+)", comp)
        if m and m.group(1) in bodies:
            out += re.findall(r"= (\w+\[[\d,]*\])\S* copy\(", comp)
    return out


class MatmulError(eqx.Module):
    """A user's error signal: `scale` times the output error M (y - y_hat), written with `@`
    (right for one run; it does not declare `batch_trailing`, so batches run in vmap)."""

    M: jax.Array
    scale: float = eqx.field(static=True, default=1.0)

    @property
    def m(self):
        return self.M.shape[0]

    def init(self, dtype=float):
        return ()

    def discretise(self, dt):
        return None

    def step(self, d, state, inputs):
        e = self.scale * (self.M @ (inputs.y - inputs.y_hat))
        return state, e, e


def mu_bar_kyp(Ae, B, Ce, Q0):
    """Independent μ̄ = 1 / max_ω λmax(G*Q0G - T - T*) (KYP; dense grid + golden refinement)."""
    n = Ae.shape[0]

    def phi(w):
        G = np.linalg.solve(1j * w * np.eye(n) - Ae, B)
        T = Ce @ G
        F = G.conj().T @ Q0 @ G - T - T.conj().T
        return float(np.linalg.eigvalsh(0.5 * (F + F.conj().T))[-1])

    w = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 4000)])
    v = np.array([phi(x) for x in w])
    k = int(np.argmax(v))
    a, b = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    g = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        c, d = b - g * (b - a), a + g * (b - a)
        if phi(c) > phi(d):
            b = d
        else:
            a = c
    return 1.0 / max(v[k], phi(0.5 * (a + b)))
