"""The closed loop as one PyTree: plant, existing controller, adaptive element, sensors."""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..control.laws import AdaptiveElement
from ..control.nominal import NominalController, Observer
from ..plants._base import AbstractPlant
from .integrators import _check_integrator
from .sensors import BandLimitedWhiteNoise


class ClosedLoop(eqx.Module):
    r"""Plant + nominal controller (2.11) + observer (2.12) + adaptive element (2.14)–(2.15).

    Arguments:
        plant: an `AbstractPlant`.
        nominal: the `NominalController` $(K_x, K_r)$.
        observer: the `Observer` $(A, B, C, L)$ of the nominal design.
        reference: the command $r(t)$ (`Step`, `PiecewiseConstant`, or any Module
            ``r(t) -> (m,)``).
        Cr: regulated-output matrix $C_r$ of the reference model (2.13), shape `(m, n_x)`.
        x0: initial plant state, shape `(plant.n_state,)`.
        xhat0: initial observer state, shape `(n_x,)`.
        dt: controller sample period $\Delta t$ (static).
        adaptive: the `AdaptiveElement`, or None for the nominal controller alone.
        noise: sensor noise on $y$, or None.
        n_substeps: plant integration substeps per sample (static).
        integrator: ``"rk4"`` or a diffrax solver instance (static).
        divergence_bound: a run whose plant state leaves $\|s\|_\infty <$ bound, or whose
            state, estimate or weights turn non-finite, is flagged and frozen.
        error_bound: a run whose tracking error $\|y_r - y_m\|_\infty$ exceeds this bound is
            flagged and frozen too (default inf). This catches runs that lose the command while
            their state stays bounded, e.g. a tumbling spacecraft ($|q| \le 1$).
    """

    plant: AbstractPlant
    nominal: NominalController
    observer: Observer
    reference: eqx.Module
    Cr: Float[Array, "m n_x"]
    x0: Float[Array, " n_state"]
    xhat0: Float[Array, " n_x"]
    adaptive: AdaptiveElement | None
    noise: BandLimitedWhiteNoise | None
    divergence_bound: Float[Array, ""]
    error_bound: Float[Array, ""]
    dt: float = eqx.field(static=True)
    n_substeps: int = eqx.field(static=True)
    integrator: str | diffrax.AbstractSolver = eqx.field(static=True)

    def __init__(
        self,
        plant,
        nominal,
        observer,
        reference,
        Cr,
        x0,
        xhat0,
        dt,
        *,
        adaptive=None,
        noise=None,
        n_substeps=1,
        integrator="rk4",
        divergence_bound=1e6,
        error_bound=float("inf"),
    ):
        self.plant = plant
        self.nominal = nominal
        self.observer = observer
        self.reference = reference
        self.Cr = jnp.atleast_2d(jnp.asarray(Cr, dtype=float))
        self.x0 = jnp.asarray(x0, dtype=float)
        self.xhat0 = jnp.asarray(xhat0, dtype=float)
        self.adaptive = adaptive
        self.noise = noise
        self.divergence_bound = jnp.asarray(divergence_bound, dtype=float)
        self.error_bound = jnp.asarray(error_bound, dtype=float)
        if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive float (the controller period), got {dt!r}")
        self.dt = float(dt)
        if not (isinstance(n_substeps, int) and n_substeps >= 1):
            raise ValueError(f"n_substeps must be an int >= 1, got {n_substeps!r}")
        self.n_substeps = n_substeps
        _check_integrator(integrator)
        self.integrator = integrator
        self._check_shapes()

    def _check_shapes(self):
        p = self.plant
        n_x, n_y, m = p.n_x, p.n_y, p.n_u
        expect = {
            "x0": (self.x0, (p.n_state,)),
            "xhat0": (self.xhat0, (n_x,)),
            "nominal.Kx": (self.nominal.Kx, (m, n_x)),
            "nominal.Kr": (self.nominal.Kr, (m, m)),
            "observer.A": (self.observer.A, (n_x, n_x)),
            "observer.B": (self.observer.B, (n_x, m)),
            "observer.C": (self.observer.C, (n_y, n_x)),
            "observer.L": (self.observer.L, (n_x, n_y)),
            "Cr": (self.Cr, (m, n_x)),
        }
        for name, (arr, shape) in expect.items():
            if np.shape(arr) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {np.shape(arr)}")
        r = self.reference(jnp.asarray(0.0))
        if np.shape(r) != (m,):
            raise ValueError(
                f"reference must return shape ({m},) (one command per control input), "
                f"got {np.shape(r)}"
            )
        if self.noise is not None and np.shape(self.noise.psd) not in ((n_y,), (1,)):
            raise ValueError(
                f"noise.psd must have shape ({n_y},) (one PSD per measured output), "
                f"got {np.shape(self.noise.psd)}"
            )
        a = self.adaptive
        if a is not None:
            if np.shape(a.M) != (m, n_y):
                raise ValueError(f"adaptive.M must have shape ({m}, {n_y}), got {np.shape(a.M)}")
            dl = a.delay_line
            if dl is not None and (dl.n_y, dl.n_u) != (n_y, m):
                raise ValueError(
                    f"adaptive.delay_line must have n_y={n_y}, n_u={m}, got {dl.n_y}, {dl.n_u}"
                )
            sizes = {"observer_state": n_x, "u_x": m, "u_r": m, "state": n_x}
            for i, c in enumerate(a.channels):
                want = sizes.get(c.source)
                if want is not None and c.basis.n_inputs != want:
                    raise ValueError(
                        f"adaptive.channels[{i}] (source {c.source!r}) needs {want} basis "
                        f"inputs, its basis has {c.basis.n_inputs}"
                    )
                if c.diagonal and c.basis.n_basis != m:
                    raise ValueError(
                        f"adaptive.channels[{i}] is diagonal, so its basis must have {m} "
                        f"functions, got {c.basis.n_basis}"
                    )
            if a.error == "state" and np.shape(a.error_map) != (m, n_x):
                raise ValueError(
                    f"adaptive.error_map must have shape ({m}, {n_x}), got {np.shape(a.error_map)}"
                )


def astype(system: ClosedLoop, dtype) -> ClosedLoop:
    """`system` with every floating-point leaf cast to `dtype` (e.g. ``jnp.float32``).

    The library follows the dtypes it is given; this is the way to run a scenario built under
    float64 in float32 (or back).
    """
    import jax

    def cast(x):
        if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating):
            return x.astype(dtype)
        return x

    return jax.tree_util.tree_map(cast, system)
