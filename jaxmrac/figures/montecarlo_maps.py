r"""Robustness maps made with the public Monte Carlo API (`jaxmrac.montecarlo`,
`jaxmrac.plotting`): not thesis figures, the examples of `docs/montecarlo.md`.

- the wing rock (§2.4, μ = 85, the delay-line law) over μ × a common scale of the Δ
  coefficients b (the function form of `montecarlo.run`);
- the wing rock over the scale of Δ(x) × the scale of the unmodeled coupling (`delta_gain`,
  `xd_gain`: named parameters of the loop);
- the Chapter 4 spacecraft (Fig. 23's law, noise off) against the nominal loop over λ₁ × λ₂
  (λ₃ = 1), a paired comparison on the same grid.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import montecarlo as mc
from .. import plotting, scenarios
from ._plot import figure, save
from ._report import Claim, FigureReport

T_WR = 30.0
T_SC = 60.0


class _MuBScale:
    """make(values) for the μ × b-scale map (a class, so that its compiled code is reused)."""

    def __init__(self, base):
        self.base = base

    def __call__(self, v):
        return self.base.replace(mu=v["mu"], b=self.base.plant.b * v["b_scale"])


class _Lambda12:
    def __init__(self, base):
        self.base = base

    def __call__(self, v):
        return self.base.replace(
            Lambda=jnp.stack([v["lambda1"], v["lambda2"], 1.0 + 0 * v["lambda1"]])
        )


def _label(ax, xlabel, ylabel, colorbar_label):
    """The axis labels of a `plotting.study_map`, with units, and its colour bar's."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    for artist in ax.collections:  # the mesh or scatter its colour bar was drawn for
        if getattr(artist, "colorbar", None) is not None:
            artist.colorbar.set_label(colorbar_label)


def reproduce_maps(out_dir) -> FigureReport:
    wr = scenarios.wing_rock(mu=85.0, allow_mu_above_mu_bar=True)
    mus = np.geomspace(20.0, 200.0, 16)
    bs = np.linspace(0.0, 2.0, 17)
    m1 = mc.run(_MuBScale(wr), {"mu": mc.grid(mus), "b_scale": mc.grid(bs)}, T_WR,
                progress=False)  # fmt: skip
    m2 = mc.run(wr, {"delta_gain": mc.grid(np.linspace(0.0, 2.0, 17)),
                     "xd_gain": mc.grid(np.linspace(0.0, 3.0, 16))}, T_WR,
                progress=False)  # fmt: skip
    sc = scenarios.spacecraft(4)
    lams = np.linspace(0.3, 2.0, 14)
    grid = {"lambda1": mc.grid(lams), "lambda2": mc.grid(lams)}
    adaptive = mc.run(_Lambda12(sc), grid, T_SC, progress=False)
    nominal = mc.run(_Lambda12(scenarios.spacecraft(4, adaptive=False)), grid, T_SC,
                     progress=False)  # fmt: skip
    paths = []
    ise = f"ISE over {T_WR:g} s (rad² s)"  # φ in rad
    err = "max |q − q_m| (–)"  # the quaternion vector part: dimensionless
    fig, ax = figure(figsize=(6.5, 4.8))
    plotting.study_map(m1, "mu", "b_scale", "ise", ax=ax, log_x=True)
    _label(ax, "μ (–)", "scale of the Δ coefficients b (–)", ise)
    paths.append(save(fig, out_dir, "mc_wing_rock_mu_b"))
    fig, ax = figure(figsize=(6.5, 4.8))
    plotting.study_map(m2, "delta_gain", "xd_gain", "ise", ax=ax)
    _label(ax, "scale of Δ(x) (–)", "scale of the unmodeled coupling x_d (–)", ise)
    paths.append(save(fig, out_dir, "mc_wing_rock_delta_xd"))
    fig, (a1, a2) = figure(1, 2, figsize=(11.0, 4.6))
    for ax, study, what in ((a1, nominal, "nominal"), (a2, adaptive, "adaptive (Fig. 23's law)")):
        plotting.study_map(study, "lambda1", "lambda2", "max_abs_error", ax=ax)
        _label(ax, "λ₁ (–)", "λ₂ (–)", err)
        ax.set_title(what, fontsize=10)  # the panel's loop
    paths.append(save(fig, out_dir, "mc_spacecraft_lambda"))
    cmp_ = mc.compare({"nominal": nominal, "adaptive": adaptive}, metric="max_abs_error")
    fig, ax = figure(figsize=(6.5, 4.2))
    plotting.cdf({"nominal": nominal, "adaptive": adaptive}, "max_abs_error", ax=ax, log_x=True)
    ax.set_xlabel(err)
    ax.set_ylabel("fraction of runs (–)")
    paths.append(save(fig, out_dir, "mc_spacecraft_cdf"))
    frac = lambda s: float(np.mean(~s.bounded))  # noqa: E731
    p = cmp_.paired["adaptive"]
    claims = [
        Claim("wing rock, mu x b-scale: fraction of the grid stopped", frac(m1), None, True,
              f"{m1.n} runs, {T_WR:g} s each"),
        Claim("wing rock, Delta x x_d scale: fraction of the grid stopped", frac(m2), None, True,
              f"{m2.n} runs"),
        Claim("spacecraft Ch. 4, lambda1 x lambda2: fraction stopped, nominal / adaptive",
              f"{frac(nominal):.3f} / {frac(adaptive):.3f}", None, True,
              f"median max |q - q_m| {cmp_.arms['nominal']['median']:.4g} / "
              f"{cmp_.arms['adaptive']['median']:.4g}; paired median difference "
              f"{p['median_difference']:.3g} over {p['both_bounded']} runs bounded in both"),
    ]  # fmt: skip
    return FigureReport("Monte Carlo maps", paths, claims)
