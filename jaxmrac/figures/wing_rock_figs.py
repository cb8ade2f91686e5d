r"""Thesis Figs. 7–12 (wing rock, §2.4) and the (κ, μ) stability map.

Each reproduction runs the public API (`jaxmrac.scenarios.wing_rock`, `jaxmrac.simulate`),
saves the figure and returns the numbers behind the thesis' statements:

- Figs. 7–8: nominal control without Δ and x_d tracks the 60° step.
- Figs. 9–10: with Δ and x_d the nominal control diverges; the thesis says the delay-line
  adaptive control (κ = 8, μ = 70) stabilises it. As printed, it does not: it drifts and diverges
  at t ≈ 14.6 s (robust to the potential reading, the observer rule and dt). The stability map
  shows why: at κ = 8 the loop is bounded only for μ ≳ 75, so μ = 70 sits just past the edge.
  We therefore also show μ = 85 (< μ̄ = 87.57), which stays bounded.
- Figs. 11–12: the Kim et al. observer-state baseline (σ = 0.005 as printed) diverges, but with
  the delay line's σ = 5e-5 it stays bounded as well, and the delay line with σ = 0.005 diverges:
  the printed comparison differs in σ, and σ is what decides it here.

The claims computed at μ = 85 carry it as their `Claim.substitute` setting: the claims report
lists them as holding only at a substitute setting, not as reproductions.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .. import design, scenarios
from ..plants.wing_rock import WingRock
from ..sim import simulate, simulate_batch
from ._plot import mark_divergence, new_axes, save, until_divergence
from ._report import Claim, FigureReport

T_FINAL = 30.0
T_MAP = 120.0
MU_PRINTED = 70.0
MU_BOUNDED = 85.0  # the bounded configuration we show beside the printed one
#: the substitute setting of the claims computed at MU_BOUNDED
MU_SUBSTITUTE = (
    f"mu = {MU_BOUNDED:g} (< mu_bar = 87.57) instead of the printed mu = {MU_PRINTED:g} (kappa = 8)"
)
DEG = 180.0 / math.pi


#: the figures show each response whole, as the thesis does: no tracking-error bound (the
#: scenario's default stops a run 60° off its reference model); the state bound still applies
NO_ERROR_BOUND = dict(error_bound=float("inf"))


def _run(T=T_FINAL, **kw):
    res = simulate(scenarios.wing_rock(**NO_ERROR_BOUND, **kw), T, save_every=4)
    t = np.asarray(res.t)
    return dict(
        t=t,
        phi=np.asarray(res.y_r[:, 0]) * DEG,
        y_m=np.asarray(res.y_m[:, 0]) * DEG,
        r=np.asarray(res.r[:, 0]) * DEG,
        u=np.asarray(res.u[:, 0]),
        u_ad=np.asarray(res.u_ad[:, 0]),
        diverged=bool(res.diverged),
        t_div=float(res.t_diverged),
        max_err=float(res.metrics.max_abs_error) * DEG,
    )


def _plot_runs(runs, key, ylabel, out_dir, name, *, ref=None, ylim=None):
    fig, ax = new_axes("t (s)", ylabel)
    if ref is not None:
        ax.plot(ref["t"], ref["r"], "k--", lw=1, label="command r")
        ax.plot(ref["t"], ref["y_m"], color="0.5", lw=1, label="reference model $y_m$ (2.13)")
    for (label, run), color in zip(runs, ["C0", "C1", "C2", "C3"]):
        ax.plot(
            run["t"], until_divergence(run["t"], run[key], run["t_div"]), color=color, label=label
        )
        mark_divergence(ax, run["t_div"], label.split(" (")[0], color, run["t"])
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.legend(fontsize=8, loc="lower right")
    return save(fig, out_dir, name)


def reproduce_fig07_08(out_dir) -> FigureReport:
    run = _run(uncertainty=False, unmodeled=False, adaptive=False)
    p7 = _plot_runs(
        [("nominal", run)],
        "phi",
        "bank angle φ (deg)",
        out_dir,
        "fig07_nominal_bank_angle",
        ref=run,
    )
    p8 = _plot_runs(
        [("nominal", run)],
        "u",
        "aileron u (rad)",
        out_dir,
        "fig08_nominal_control",
    )
    final = float(run["phi"][-1])
    return FigureReport(
        "7-8",
        [p7, p8],
        [
            Claim("final bank angle at t = 30 s (deg)", final, "tracks 60", abs(final - 60) < 0.5),
            Claim(
                "max |φ − y_m| (deg)",
                run["max_err"],
                None,
                run["max_err"] < 0.5,
                "sampled-data loop vs the continuous reference model",
            ),
            Claim(
                "max |u| (rad)",
                float(np.max(np.abs(run["u"]))),
                None,
                True,
                "u(0) = K_r r0 = 2·60° = 2.09 rad",
            ),
        ],
    )


def reproduce_fig09_10(out_dir) -> FigureReport:
    nominal = _run(adaptive=False)
    printed = _run()
    bounded = _run(mu=MU_BOUNDED)
    mus = np.linspace(70.0, 90.0, 41)
    t_div, mub = stability_map(np.array([8.0]), mus)
    edge = float(mus[np.isinf(t_div[0])].min()) if np.isinf(t_div[0]).any() else float("nan")
    runs = [
        ("nominal", nominal),
        ("adaptive, printed κ=8, μ=70", printed),
        (f"adaptive, κ=8, μ={MU_BOUNDED:g}", bounded),
    ]
    p9 = _plot_runs(
        runs,
        "phi",
        "bank angle φ (deg)",
        out_dir,
        "fig09_bank_angle_uncertain",
        ref=bounded,
        ylim=(-60, 150),
    )
    p10 = _plot_runs(
        runs,
        "u",
        "aileron u (rad)",
        out_dir,
        "fig10_control_uncertain",
        ylim=(-8, 8),
    )
    return FigureReport(
        "9-10",
        [p9, p10],
        [
            Claim(
                "nominal diverges (t_div, s)",
                nominal["t_div"],
                "goes unstable",
                nominal["diverged"],
            ),
            Claim(
                "adaptive as printed (κ=8, μ=70) bounded over 30 s",
                not printed["diverged"],
                "stabilises",
                not printed["diverged"],
                reason=f"diverges at t = {printed['t_div']:.2f} s; at κ = 8 the loop stays "
                f"bounded over {T_MAP:g} s only for μ ≥ {edge:.1f} (μ̄ = {mub[0]:.2f}): μ = 70 is "
                "past the edge",
            ),
            Claim(
                f"adaptive κ=8, μ={MU_BOUNDED:g} bounded over 30 s",
                not bounded["diverged"],
                "stabilises",
                not bounded["diverged"],
                f"max |φ − y_m| = {bounded['max_err']:.2f} deg, final φ = "
                f"{bounded['phi'][-1]:.2f} deg",
                substitute=MU_SUBSTITUTE,
            ),
        ],
    )


def reproduce_fig11_12(out_dir) -> FigureReport:
    kim = _run(basis="observer-states", mu=MU_BOUNDED)  # σ = 0.005 as printed for Fig. 11
    kim_printed = _run(basis="observer-states")  # and μ = 70 as printed
    kim_same_sigma = _run(basis="observer-states", mu=MU_BOUNDED, sigma=0.05 / 1000)
    delay = _run(mu=MU_BOUNDED)  # σ = 0.05/γ = 5e-5 as printed for Fig. 9
    delay_kim_sigma = _run(mu=MU_BOUNDED, sigma=0.005)
    runs = [
        (f"Kim et al., observer states (σ=0.005, μ={MU_BOUNDED:g})", kim),
        (f"delay line (σ=5e-5, μ={MU_BOUNDED:g})", delay),
        (f"Kim et al., observer states (σ=5e-5, μ={MU_BOUNDED:g})", kim_same_sigma),
    ]
    p11 = _plot_runs(
        runs,
        "phi",
        "bank angle φ (deg)",
        out_dir,
        "fig11_bank_angle_kim_vs_delay",
        ref=delay,
        ylim=(-60, 150),
    )
    p12 = _plot_runs(
        runs,
        "u",
        "aileron u (rad)",
        out_dir,
        "fig12_control_kim_vs_delay",
        ylim=(-8, 8),
    )
    return FigureReport(
        "11-12",
        [p11, p12],
        [
            Claim(
                "Kim baseline with the printed σ = 0.005 and μ = 70 diverges (t_div, s)",
                kim_printed["t_div"],
                "goes unstable",
                kim_printed["diverged"],
                f"with μ = {MU_BOUNDED:g}, as plotted: diverges at t = {kim['t_div']:.2f} s",
            ),
            Claim(
                "delay line with its printed σ = 5e-5 bounded over 30 s",
                not delay["diverged"],
                "stable",
                not delay["diverged"],
                "with the printed μ = 70 it diverges (Fig. 9)",
                substitute=MU_SUBSTITUTE,
            ),
            Claim(
                "Kim baseline with the delay line's σ = 5e-5 diverges",
                kim_same_sigma["diverged"],
                "(implied: the basis makes the difference)",
                kim_same_sigma["diverged"],
                substitute=MU_SUBSTITUTE,
                reason=f"it stays bounded (max |φ − y_m| = {kim_same_sigma['max_err']:.1f} deg vs "
                f"{delay['max_err']:.1f} deg for the delay line), and the delay line with "
                f"σ = 0.005 diverges too (t = {delay_kim_sigma['t_div']:.2f} s): in this "
                "reproduction Fig. 11's difference comes from σ, not from the basis",
            ),
        ],
    )


def stability_map(kappas, mus, T=T_MAP):
    r"""Divergence time of the delay-line adaptive wing rock over a (κ, μ) grid.

    One `simulate_batch` over the observer gain $L(\kappa)$ and μ (both named parameters);
    μ ≥ μ̄ points are simulated too (the μ̄ check is overridden) so that the map shows the whole
    plane.

    Returns:
        (t_div, mu_bar): divergence times, shape `(len(kappas), len(mus))` (inf = bounded over
        `T`), and μ̄(κ) for $Q_0 = I_2$, M = 1.
    """
    A, B, C = WingRock.nominal_model()
    Kx = scenarios.wing_rock_design(8.0)["Kx"]
    Ls = np.stack([design.observer_gain_kappa(A, B, C, Kx, k) for k in kappas])
    mub = np.array([design.mu_bar(A - L @ C, B, C, np.eye(2)) for L in Ls])
    base = scenarios.wing_rock(allow_mu_above_mu_bar=True, **NO_ERROR_BOUND)
    grid = dict(
        L=jnp.asarray(np.repeat(Ls, len(mus), axis=0)),
        mu=jnp.asarray(np.tile(np.asarray(mus, dtype=float), len(kappas))),
    )
    res = simulate_batch(lambda p: base.replace(**p), T, params=grid, save_every=100)
    return np.asarray(res.t_diverged).reshape(len(kappas), len(mus)), mub


def reproduce_stability_map(out_dir) -> FigureReport:
    from .. import plotting

    kappas = np.arange(2.0, 12.5, 0.5)
    mus = np.geomspace(5.0, 250.0, 36)
    t_div, mub = stability_map(kappas, mus)
    fig, ax = new_axes("observer speed-up κ (–)", "μ (–)", figsize=(7.0, 5.0))
    shown = np.where(np.isfinite(t_div), t_div, np.nan)
    plotting.robustness_map(kappas, mus, shown, ax=ax, xlabel="observer speed-up κ (–)",
                            ylabel="μ (–)", log_y=True,
                            label="divergence time (s)", cmap=matplotlib_cmap(), vmin=0,
                            vmax=T_MAP)  # fmt: skip
    ax.plot(kappas, mub, "k-", lw=2, label=r"$\bar\mu(\kappa)$ (Lemma 2.2.1, Fig. 6)")
    ax.plot([8.0], [70.0], "r*", ms=14, label="printed: κ = 8, μ = 70")
    ax.plot([8.0], [MU_BOUNDED], "g*", ms=12, label=f"κ = 8, μ = {MU_BOUNDED:g}")
    ax.legend(fontsize=8, loc="upper left")
    path = save(fig, out_dir, "wing_rock_stability_map")
    i8 = int(np.argmin(np.abs(kappas - 8.0)))
    bounded_mus = mus[np.isinf(t_div[i8])]
    lo = float(bounded_mus.min()) if bounded_mus.size else float("nan")
    return FigureReport(
        "stability map",
        [path],
        [
            Claim(
                "smallest bounded μ on the grid at κ = 8",
                lo,
                None,
                True,
                f"μ = 70 < {lo:.1f}: the printed configuration is past the edge",
            ),
            Claim(
                "fraction of μ < μ̄ grid points that stay bounded",
                float(np.mean(np.isinf(t_div)[mus[None, :] < mub[:, None]])),
                None,
                True,
                "μ < μ̄ is the theorem's sufficient condition for UUB; small μ over-damps "
                "the weights (ζζᵀ/2μ) so the loop behaves like the nominal one and diverges",
            ),
        ],
    )


def matplotlib_cmap():
    import matplotlib

    return matplotlib.colormaps["magma"].with_extremes(bad="white")
