r"""Thesis Figs. 26–35 (flexible UAV, Ch. 5) and the design numbers of §5.3–5.5.

Each reproduction runs the public API (`jaxmrac.scenarios.flexible_uav`, `jaxmrac.simulate`,
`jaxmrac.simulate_batch`), saves the figures and returns the numbers behind the thesis'
statements. Altitudes in ft (inferred units), a unit step command $h_c = 1$ ft (the thesis
prints none).

- Figs. 26–27 (the printed 4- and 9-state models, nominal PI/LQR + Kalman): reproduce; Tables
  1–2, $U_0$, $K_{x^*}$ (5.10), $L$ (5.14) and the δe→h transfer function (5.17)–(5.19) are
  recomputed.
- Figs. 28–35 run on **a surrogate** (`jaxmrac.plants.flexible_uav`): the printed 44-state
  model is incomplete. Every claim about them is marked ``surrogate``. The sweep over the
  surrogate's coupling gain $k$ (`reproduce_fig28_29`) is the main result: the nominal loop
  goes unstable above $k = 0.88$ (Fig. 28's claim holds there), but the adaptive loops
  tolerate *less* coupling than the nominal one, so Fig. 29's claim (the adaptive element
  restores tracking) does not reproduce at any $k$ of the grid. Figs. 30–35 (noise, filter,
  Λ) are therefore run at a coupling where every adaptive variant stays bounded
  (`K_BOUNDED`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal

from .. import design
from ..plants import flexible_uav as fu
from ..scenarios import _flexible_uav as S
from ..scenarios import flexible_uav, flexible_uav_design
from ..sim import simulate, simulate_batch
from ..sim.metrics import HighPassRMS
from ._plot import figure, mark_divergence, save, until_divergence
from ._report import Claim, FigureReport

T_NOMINAL = 300.0  # the slowest closed-loop pole is -0.019 1/s: 300 s is 5.7 time constants
T_ADAPTIVE = 60.0
K_DEFAULT = 1.0  # the scenario's default coupling, above the nominal boundary (Fig. 28)
K_BOUNDED = 0.01  # Figs. 30-35: every adaptive variant of the 45-surrogate is bounded here
K_GRID = np.round(np.arange(0.0, 2.0001, 0.05), 4)
N_SEEDS = 4
HP_CUTOFF_HZ = 2.0  # above every mode of Table 3 (<= 11.5 rad/s = 1.83 Hz)
SAVE_EVERY = 25  # 0.1 s


# ------------------------------------------------------------------------------------------
# linear analysis of the nominal loop
# ------------------------------------------------------------------------------------------


def plant_matrices(plant: fu.FlexibleUAV):
    r"""$(A_f, B_f, C_f)$ of the whole linear plant $\dot s = A_f s + B_f u$, $y = C_f s$
    (rigid part and unmodeled modes, with Λ and the coupling)."""
    A, B, C = (np.asarray(x) for x in (plant.A, plant.B, plant.C))
    BL = B * np.asarray(plant.Lambda)[None, :]
    n, nd = plant.n_x, plant.n_state - plant.n_x
    if nd == 0:
        return A, BL, C
    kappa = np.asarray(plant.mode_gains)[np.asarray(plant.mode_of_state)]
    G = float(plant.coupling) * np.asarray(plant.mode_C) * kappa[None, :]
    Af = np.block([[A, BL @ G], [np.zeros((nd, n)), np.asarray(plant.mode_A)]])
    return Af, np.vstack([BL, np.asarray(plant.mode_B)]), np.hstack([C, np.zeros((3, nd))])


def nominal_loop_matrix(system) -> np.ndarray:
    r"""The continuous-time closed-loop matrix of the nominal loop (plant, the integrator
    $\dot x_{int} = h_c - C_i y$ (5.8), the observer (5.15) with $u_n = -K\hat x^*$), state
    $[s;\ x_{int};\ \hat x^*]$: the structure `jm.scenarios.flexible_uav` builds (an observed
    integrator, $K_i = 0$)."""
    A, B, C = plant_matrices(system.plant)
    ob, K, nom = system.observer, np.asarray(system.nominal.Kx), system.nominal
    if not (getattr(nom, "observed", False) and not np.any(np.asarray(nom.Ki))):
        raise ValueError("nominal_loop_matrix needs an IntegralController(observed=True, Ki=0)")
    As, Bs, Cs, L = (np.asarray(x) for x in (ob.A, ob.B, ob.C, ob.L))
    n = A.shape[0]
    N = n + 1 + As.shape[0]
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[:n, n + 1 :] = -B @ K
    M[n, :n] = -(np.asarray(nom.Ci) @ C)[0]
    Ys = np.zeros((Cs.shape[0], N))
    Ys[:3, :n] = C
    Ys[3, n] = 1.0
    M[n + 1 :, n + 1 :] = As - Bs @ K - L @ Cs
    M[n + 1 :] += L @ Ys
    return M


def max_real_eig(system) -> float:
    return float(np.linalg.eigvals(nominal_loop_matrix(system)).real.max())


def nominal_boundary(model: str = "45-surrogate", hi: float = 5.0, **kw) -> float:
    """The smallest coupling k at which the nominal loop has an unstable eigenvalue
    (bisection on k in [0, hi]; inf if stable up to `hi`)."""
    base = flexible_uav(model, adaptive=False, **kw)
    unstable = lambda k: max_real_eig(base.replace(coupling=k)) > 0  # noqa: E731
    if not unstable(hi):
        return float("inf")
    lo = 0.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return hi


# ------------------------------------------------------------------------------------------
# running and measuring
# ------------------------------------------------------------------------------------------


def _unpack(res, i=None):
    pick = (lambda x: np.asarray(x)) if i is None else (lambda x: np.asarray(x[i]))
    t = pick(res.t)
    return dict(
        t=t,
        h=pick(res.y_r)[:, 0],
        h_m=pick(res.y_m)[:, 0],
        r=pick(res.r)[:, 0],
        u=pick(res.u),
        u_ad=pick(res.u_ad),
        W=[pick(w).reshape(len(t), -1) for w in res.W],
        status=int(pick(res.metrics.status)),
        t_div=float(pick(res.metrics.t_diverged)),
        extra={k: float(pick(v)) for k, v in res.metrics.extra.items()},
    )


def _run(system, T, save_every=SAVE_EVERY):
    return _unpack(simulate(system, T, save_every=save_every))


NOISE_METRICS = {
    "hp_uad": HighPassRMS("u_ad", HP_CUTOFF_HZ),
    "hp_W": HighPassRMS("W", HP_CUTOFF_HZ),
    "hp_u": HighPassRMS("u", HP_CUTOFF_HZ),
}


def _seeds(system, T):
    """`N_SEEDS` noisy runs (keys 0 … N_SEEDS-1) with the streamed high-pass RMS."""
    keys = jax.vmap(jax.random.key)(np.arange(N_SEEDS))
    res = simulate_batch(system, T, keys, save=True, save_every=SAVE_EVERY,
                         metrics=NOISE_METRICS, layout="vmap")  # fmt: skip
    return [_unpack(res, i) for i in range(N_SEEDS)]


def _mean(runs, name):
    return float(np.mean([r["extra"][name] for r in runs]))


def _err(run, t0=0.0):
    sel = run["t"] >= t0
    return float(np.max(np.abs(run["h"][sel] - run["h_m"][sel])))


def _rise(run, level):
    """The first time h reaches `level` of the command."""
    idx = np.nonzero(run["h"] >= level * run["r"])[0]
    return float(run["t"][idx[0]]) if idx.size else float("inf")


def _status_name(code: int) -> str:
    from ..sim import Status

    return Status(code).name


# ------------------------------------------------------------------------------------------
# plotting
# ------------------------------------------------------------------------------------------


#: the inputs' unit: the plant's angles are in rad (`jaxmrac.plants.flexible_uav`); the thesis
#: gives the throttle none, so δ_T is in the model's own units
U_UNIT = "rad; $\\delta_T$: model units"
CHANNELS = ("elevator $\\delta_e$", "throttle $\\delta_T$", "flaps $\\delta_f$")


def _plot_step(run, out_dir, name, *, label="h", legend_title=None):
    fig, (ax1, ax2) = figure(2, 1, sharex=True, figsize=(8.0, 6.0))
    t = run["t"]
    ax1.plot(t, until_divergence(t, run["h"], run["t_div"]), label=label)
    ax1.plot(t, until_divergence(t, run["h_m"], run["t_div"]), "--", lw=1,
             label="reference model $h_m$")  # fmt: skip
    ax1.plot(t, run["r"], ":", color="k", lw=1, label="command $h_c$")
    mark_divergence(ax1, run["t_div"], "run", "C3", t)
    ax1.set_ylabel("altitude h (ft)")
    ax1.legend(fontsize=8, loc="lower right", title=legend_title, title_fontsize=8)
    ax1.grid(True, alpha=0.3)
    for i, lab in enumerate(CHANNELS):
        ax2.plot(t, until_divergence(t, run["u"][:, i], run["t_div"]), lw=1, label=lab)
    ax2.set_ylabel(f"inputs u ({U_UNIT})")
    ax2.set_xlabel("t (s)")
    ax2.legend(fontsize=8)
    ax2.grid(True, alpha=0.3)
    return save(fig, out_dir, name)


def _plot_adaptive(run, out_dir, name, *, legend_title=None):
    fig, axs = figure(3, 1, sharex=True, figsize=(8.0, 7.5))
    t = run["t"]
    cut = lambda x: until_divergence(t, x, run["t_div"])  # noqa: E731
    axs[0].plot(t, cut(run["h"]), label="h")
    axs[0].plot(t, cut(run["h_m"]), "--", lw=1, label="reference model $h_m$")
    axs[0].plot(t, run["r"], ":", color="k", lw=1, label="command $h_c$")
    mark_divergence(axs[0], run["t_div"], "run", "C3", t)
    axs[0].set_ylabel("altitude h (ft)")
    axs[0].legend(fontsize=8, loc="lower right", title=legend_title, title_fontsize=8)
    for i, lab in enumerate(CHANNELS):
        axs[1].plot(t, cut(run["u_ad"][:, i]), lw=0.6, label=lab)
    axs[1].set_ylabel(f"$u_{{ad}}$ ({U_UNIT})")
    axs[1].legend(fontsize=7, loc="upper right", ncol=3)
    W = np.concatenate(run["W"], axis=1) if run["W"] else np.zeros((len(t), 1))
    every = max(1, W.shape[1] // 60)  # about 60 of the ~900 weights
    axs[2].plot(t, cut(W[:, ::every]), lw=0.4)
    axs[2].set_ylabel(f"$\\hat W$, every {every}-th (unit of u)")
    axs[2].set_xlabel("t (s)")
    for ax in axs:
        ax.grid(True, alpha=0.3)
    return save(fig, out_dir, name)


# ------------------------------------------------------------------------------------------
# Figs. 26–27 and the design numbers
# ------------------------------------------------------------------------------------------


def eigenvalue_errors():
    """Max |Δλ| of the 4-state model vs Table 1 and of the 9-state model vs Table 2, as
    printed and with A.8's 0.704 in the short period."""
    A4, _, _ = fu.longitudinal_model()
    ev4 = np.linalg.eigvals(A4[:4, :4])
    e1 = _match(ev4, fu.expand_eigenvalues(fu.TABLE1))
    A9, _, _ = fu.modal_model()
    ev9 = np.linalg.eigvals(A9[:8, :8])
    t2 = fu.expand_eigenvalues(fu.TABLE2)
    t2_fixed = fu.expand_eigenvalues(
        tuple(complex(-2.76, 0.704) if e == complex(-2.76, 0.740) else e for e in fu.TABLE2)
    )
    return e1, _match(ev9, t2), _match(ev9, t2_fixed)


def _match(computed, printed) -> float:
    """max |Δλ| after pairing each printed eigenvalue with the nearest computed one."""
    computed = list(computed)
    worst = 0.0
    for p in printed:
        j = int(np.argmin([abs(c - p) for c in computed]))
        worst = max(worst, abs(computed.pop(j) - p))
    return worst


def u0_estimates() -> dict[str, float]:
    r"""Three independent estimates of the unprinted trim speed $U_0$ (ft/s):

    - ``gravity``: $A_{14} = -g\cos\gamma_0/U_0 = -0.5529$ with $g = 32.174$ ft/s², level trim;
    - ``lqr``: the $U_0$ whose LQR gain on (5.9) is nearest (RMS) to the printed (5.10) (on
      [50, 66] ft/s, a 0.25 grid refined to 0.01);
    - ``kalman``: the (h, h) entry of the filter Riccati equation, which has no process noise
      ($B^*$'s h row is 0): $0 = 2(A^*P)_{hh} - (LR_vL^T)_{hh}$ with $P$'s h column
      $= L_{:,h} R_{v,h}$ (the h measurement), so $U_0 = (LR_vL^T)_{hh} /
      (2R_{v,h}(L_{\theta h} - L_{\alpha h}))$, from the printed $L$ (5.14) alone.
    """
    grav = -fu.G_FT / fu.A4[0][3]
    K = np.array(S.K_PRINTED)

    def rms(U):
        As, Bs, _, _ = S.design_model(U)
        Kl, _, _ = design.lqr(As, Bs, np.diag(S.QBAR), np.diag(S.R_LQR))
        return float(np.sqrt(np.mean((Kl - K) ** 2)))

    grid = np.arange(50.0, 66.0, 0.25)
    i = int(np.argmin([rms(U) for U in grid]))
    fine = np.linspace(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)], 51)
    lqr = float(fine[int(np.argmin([rms(U) for U in fine]))])
    L, Rv = np.array(S.L_PRINTED), np.array(S.RV)
    kal = float((L[4] ** 2 * Rv).sum() / (2.0 * Rv[2] * (L[3, 2] - L[1, 2])))
    return dict(gravity=float(grav), lqr=lqr, kalman=kal)


def k_rounding_spread(entry=(1, 0)) -> tuple[float, float]:
    r"""The interval an entry of the LQR gain (default K(2, 1), the largest (5.10) error) can
    take when B (A.2) varies within its print rounding: each entry of B's first three rows by
    ± 0.5e-4 (half a unit of the 4th decimal it is printed to; θ' = q has no input). To first
    order, $K_{ij} \pm \sum_{ab} |\partial K_{ij}/\partial B_{ab}|\cdot 0.5\cdot10^{-4}$, the
    derivatives by central differences."""
    As, Bs, _, _ = S.design_model()

    def k_of(B):
        K, _, _ = design.lqr(As, B, np.diag(S.QBAR), np.diag(S.R_LQR))
        return K[entry]

    k0, half, h = k_of(Bs), 0.5e-4, 1e-7
    slope = 0.0
    for a in range(3):
        for b in range(3):
            E = np.zeros_like(Bs)
            E[a, b] = h
            slope += abs(k_of(Bs + E) - k_of(Bs - E)) / (2 * h)
    return float(k0 - slope * half), float(k0 + slope * half)


def transfer_function_de_h():
    r"""Gain, zeros and poles of the 9-state model's $h/\delta_e$ (5.17)–(5.19)."""
    A, B, C = fu.modal_model()
    num, den = scipy.signal.ss2tf(A, B[:, :1], C[2:3], np.zeros((1, 1)))
    num = num[0]
    lead = np.nonzero(np.abs(num) > 1e-9 * np.abs(num).max())[0][0]  # round-off leading terms
    z, p, k = scipy.signal.tf2zpk(num[lead:], den)
    return float(k), z, p  # k: the gain of the monic factors, as (5.18) writes it


def reproduce_fig26_27(out_dir) -> FigureReport:
    """Figs. 26–27: the nominal PI/LQR + Kalman design on the printed 4- and 9-state models."""
    f26 = _run(flexible_uav("4-state", adaptive=False), T_NOMINAL)
    f27 = _run(flexible_uav("9-state", adaptive=False), T_NOMINAL)
    s26 = flexible_uav("4-state", adaptive=False)
    s27 = flexible_uav("9-state", adaptive=False)
    paths = [_plot_step(f26, out_dir, "fig26"), _plot_step(f27, out_dir, "fig27")]
    e1, e2, e2_fixed = eigenvalue_errors()
    u0 = u0_estimates()
    d_a = flexible_uav_design(measurement="alpha", observer_gain="kalman")
    d_q = flexible_uav_design(measurement="q", observer_gain="kalman")
    K = np.array(S.K_PRINTED)
    dK = np.abs(d_a["K_lqr"] - K)
    iK = np.unravel_index(int(np.argmax(dK)), dK.shape)
    lo, hi = k_rounding_spread(iK)
    eL_a = float(np.abs(d_a["L_kalman"] - np.array(S.L_PRINTED)).max())
    eL_q = float(np.abs(d_q["L_kalman"] - np.array(S.L_PRINTED)).max())
    eig_plus = float(np.linalg.eigvals(d_a["A"] + d_a["B"] @ K).real.max())
    gain, z, p = transfer_function_de_h()
    lateral = np.array([-9.64, -1.15, complex(-0.121, 0.0587), complex(-0.121, -0.0587)])
    cancel = max(float(np.min(np.abs(z - lam))) for lam in lateral)
    t90_26, t90_27 = _rise(f26, 0.9), _rise(f27, 0.9)
    des = dict(design=True)
    claims = [
        Claim("Table 1: max |eig(A.1) - printed|", e1, "Table 1", e1 < 0.01,
              "the printed values are rounded to 2-3 digits (-2.805 prints as -2.81)", **des),
        Claim("Table 2: max |eig(A.7, A.8) - printed| with A.8's short period 0.704", e2_fixed,
              "Table 2", e2_fixed < 0.01,
              f"with Table 2's printed 0.740: {e2:.3f}. 0.740 is the typo: Table 2's own "
              "frequency 2.850 = |-2.76 + 0.704i| (0.740 gives 2.857), and the text says "
              "2.85 rad/s", **des),
        Claim("U0 from A(1,4) = -g/U0 (g = 32.174 ft/s^2)", u0["gravity"], None,
              abs(u0["gravity"] - 58.0) < 0.6,
              f"not printed in the thesis; LQR fit of (5.10): {u0['lqr']:.2f}; Kalman (h,h) entry of (5.14): "
              f"{u0['kalman']:.3f}. Three independent routes agree on U0 = 58 ft/s: feet", **des),
        Claim("U0 from the LQR fit of K (5.10), RMS-best", u0["lqr"], None,
              abs(u0["lqr"] - 58.0) < 1.0, "not printed in the thesis; U0 in [50, 66] ft/s on a 0.25 grid, refined to 0.01",
              **des),
        Claim("U0 from the Kalman gain L (5.14), (h,h) Riccati entry", u0["kalman"],
              None, abs(u0["kalman"] - 58.0) < 0.1,
              "not printed in the thesis; independent of the measurement reading and of B", **des),
        Claim("K (5.10) by LQR, U0 = 58: max |K - K_printed|", float(dK.max()), "(5.10)",
              lo <= K[iK] <= hi or float(dK.max()) < 0.05,
              f"largest at K{tuple(int(i) + 1 for i in iK)} = {d_a['K_lqr'][iK]:.2f} vs "
              f"{K[iK]:.2f}; with B (A.2) varied within its print rounding (4 decimals, "
              f"1 significant digit for most entries), K{tuple(int(i) + 1 for i in iK)} ranges over [{lo:.2f}, {hi:.2f}] (first order): the error is B's rounding. "
              f"u_n = -K x (2.11): with the printed (5.11) u_n = +K x the loop has an "
              f"eigenvalue at +{eig_plus:.3f}", **des),
        Claim("L (5.14) by Kalman, W = B*B*^T, 2nd measurement alpha: max |L - L_printed|",
              eL_a, "(5.14)", eL_a < 0.02,
              f"with the text's q measurement: {eL_q:.3f} (its column 2 pattern differs); "
              "the printed L is the Kalman gain for alpha (docs/flexible_uav.md)", **des),
        Claim("Fig. 26 nominal, 4-state: max Re eig of the loop", max_real_eig(s26),
              "stable", max_real_eig(s26) < 0, "continuous-time loop, plant + integrator + "
              "observer (5.15)"),
        Claim("Fig. 26 nominal, 4-state: h(300 s) / h_c", float(f26["h"][-1]),
              "zero steady-state error", abs(f26["h"][-1] - 1.0) < 1e-3,
              f"t90 = {t90_26:.1f} s, overshoot {max(f26['h'].max() - 1, 0):.3f} ft"),
        Claim("Fig. 27 nominal, 9-state: max Re eig of the loop", max_real_eig(s27),
              "stable", max_real_eig(s27) < 0, "its output rows 1-2 fed as [u/U0, q]"),
        Claim("Fig. 27 nominal, 9-state: h(300 s) / h_c", float(f27["h"][-1]),
              "adequate tracking", abs(f27["h"][-1] - 1.0) < 1e-3,
              f"t90 = {t90_27:.1f} s, overshoot {max(f27['h'].max() - 1, 0):.3f} ft"),
        Claim("(5.18): gain of h/de (9-state)", gain, -0.32, abs(gain + 0.32) < 0.01,
              f"zeros {np.round(np.sort_complex(z), 3).tolist()}", **des),
        Claim("(5.19): lateral poles cancelled by zeros, max distance", cancel,
              "nearly cancelled", cancel < 0.01,
              "poles -9.64, -1.15, -0.121 +- 0.0587i against the nearest zeros", **des),
    ]  # fmt: skip
    return FigureReport("26-27", paths, claims)


# ------------------------------------------------------------------------------------------
# Figs. 28–29: the surrogate, and the sweep over its coupling gain
# ------------------------------------------------------------------------------------------

#: the loops of the sweep: label -> (model, scenario keywords)
SWEEP_LOOPS = {
    "nominal": ("45-surrogate", dict(adaptive=False)),
    "adaptive (2.23), Fig. 29": ("45-surrogate", dict()),
    "adaptive (4.18)-(4.19), gamma_W2 = 10, Lambda = I": (
        "45-surrogate", dict(chapter=4, Lambda=(1.0, 1.0, 1.0))),
    "nominal, 41-surrogate": ("41-surrogate", dict(adaptive=False)),
    "adaptive (2.23), 41-surrogate": ("41-surrogate", dict()),
}  # fmt: skip


def coupling_sweep(model, ks=K_GRID, T=T_ADAPTIVE, **kw):
    """`(status, t_diverged)` of the loop at each coupling gain in `ks`: one vmapped batch."""
    base = flexible_uav(model, coupling=K_DEFAULT, **kw)
    res = simulate_batch(_with_coupling(base), T, params=jnp.asarray(ks, float), layout="vmap")
    return np.asarray(res.metrics.status), np.asarray(res.metrics.t_diverged)


def _with_coupling(base):
    return lambda k: base.replace(coupling=k)


def _first_unstable(ks, status):
    bad = np.nonzero(np.asarray(status) != 0)[0]
    return float(ks[bad[0]]) if bad.size else float("inf")


def _stable_range_end(ks, status):
    """The largest k of the grid below which every run is bounded."""
    bad = np.nonzero(np.asarray(status) != 0)[0]
    return float(ks[bad[0] - 1]) if bad.size and bad[0] > 0 else (
        float("nan") if bad.size else float(ks[-1]))  # fmt: skip


def reproduce_fig28_29(out_dir) -> FigureReport:
    """Figs. 28–29 on the 45-state surrogate at k = 1, the stability of the nominal and the
    adaptive loops against k (a vmapped sweep), and the adaptive design numbers of §5.4."""
    sweeps = {name: coupling_sweep(m, **kw) for name, (m, kw) in SWEEP_LOOPS.items()}
    k_nom = nominal_boundary("45-surrogate")
    k_nom41 = nominal_boundary("41-surrogate")
    kf = np.linspace(0.0, 2.0, 201)
    base = flexible_uav("45-surrogate", adaptive=False)
    base41 = flexible_uav("41-surrogate", adaptive=False)
    re45 = [max_real_eig(base.replace(coupling=k)) for k in kf]
    re41 = [max_real_eig(base41.replace(coupling=k)) for k in kf]
    f28 = _run(flexible_uav("45-surrogate", adaptive=False), T_ADAPTIVE)
    f29 = _run(flexible_uav("45-surrogate"), T_ADAPTIVE)
    f29_k0 = _run(flexible_uav("45-surrogate", coupling=0.0), T_ADAPTIVE)
    f27 = _run(flexible_uav("9-state", adaptive=False), T_ADAPTIVE)
    # diagnostics on the 41-surrogate (one compiled program, values only change): the printed
    # L and M with the text's q measurement, and the adaptation gain
    mixed = _run(flexible_uav("41-surrogate", measurement="q", observer_gain="printed",
                              M="printed"), T_ADAPTIVE)  # fmt: skip
    consistent = _run(flexible_uav("41-surrogate"), T_ADAPTIVE)
    by_gamma = {g: _run(flexible_uav("41-surrogate", coupling=1.5, gamma=g), T_ADAPTIVE)
                for g in (1000.0, 10.0, 0.1)}  # fmt: skip

    fig, (ax1, ax2) = figure(2, 1, sharex=True, figsize=(8.0, 7.0))
    ax1.plot(kf, re45, label="45-surrogate (9-state rigid part)")
    ax1.plot(kf, re41, label="41-surrogate (4-state rigid part)")
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.axvline(K_DEFAULT, color="C3", ls=":", lw=1, label=f"default k = {K_DEFAULT:g}")
    ax1.set_ylabel("nominal loop: max Re eig (1/s)")
    ax1.legend(fontsize=8, title="surrogate UAV models", title_fontsize=8)
    ax1.grid(True, alpha=0.3)
    for i, (name, (_, td)) in enumerate(sweeps.items()):
        shown = np.where(np.isfinite(td), td, T_ADAPTIVE)
        ax2.plot(K_GRID, shown, "o-", ms=3, color=f"C{i}", label=name)
    ax2.set_ylabel(f"time bounded, of {T_ADAPTIVE:g} s (s)")
    ax2.set_xlabel("coupling gain k of the unmodeled modes (–)")
    ax2.legend(fontsize=7, loc="center right", framealpha=0.9)
    ax2.grid(True, alpha=0.3)
    on = f"45-state surrogate, k = {K_DEFAULT:g}"
    paths = [
        save(fig, out_dir, "uav_stability_vs_k"),
        _plot_step(f28, out_dir, "fig28", legend_title=on),
        _plot_adaptive(f29, out_dir, "fig29", legend_title=on),
    ]

    st_nom, _ = sweeps["nominal"]
    st_ad, _ = sweeps["adaptive (2.23), Fig. 29"]
    st_ad4, _ = sweeps["adaptive (4.18)-(4.19), gamma_W2 = 10, Lambda = I"]
    st_nom41, _ = sweeps["nominal, 41-surrogate"]
    st_ad41, _ = sweeps["adaptive (2.23), 41-surrogate"]
    rescued = [float(k) for k, a, b in zip(K_GRID, st_nom, st_ad) if a != 0 and b == 0]
    sim_nom = _first_unstable(K_GRID, st_nom)
    d = flexible_uav_design()
    Q0s = np.eye(6) / np.linalg.norm(d["M0"])
    mb_s = design.mu_bar(d["Ae"], d["B"], d["M"] @ d["C"], Q0s)
    eM = float(np.abs(d["M0"] / np.linalg.norm(d["M0"]) - d["M"]).max())
    dq = flexible_uav_design(measurement="q", observer_gain="printed", M="M0")
    eMq = float(np.abs(dq["M0"] / np.linalg.norm(dq["M0"]) - d["M"]).max())
    c_I, c_s = _c_432(d, np.eye(6)), _c_432(d, Q0s)
    q98 = q0_for_mu_bar(d)
    c_98 = _c_432(d, q98 * np.eye(6))
    ev = np.linalg.eigvals(plant_matrices(flexible_uav("45-surrogate").plant)[0])
    modes = fu.expand_eigenvalues(fu.SURROGATE_MODES)
    e_modes = _match(ev, modes)
    sur, des = dict(surrogate=True), dict(design=True)
    claims = [
        Claim("surrogate: its unmodeled eigenvalues vs Table 3's 36 non-rigid ones",
              e_modes, "Table 3", e_modes < 1e-9,
              "by construction (real Jordan form); its rigid modes are the 9-state model's "
              "(Table 2), not Table 3's (e.g. short period -2.76 +- 0.704i vs -2.52 +- 0.557i)",
              **sur, **des),
        Claim("M (5.20) vs M0/||M0||_F of (2.29), Q0 = I, alpha measurement", eM, "(5.20)",
              eM < 0.1, f"||M0||_F = {np.linalg.norm(d['M0']):.5f}; with the q measurement "
              f"{eMq:.3f} (the pattern differs): M, like L, was computed for alpha", **des),
        Claim("mu_bar (Lemma 2.2.1), printed M, Q0 = I", d["mu_bar"], S.MU_BAR_PRINTED,
              abs(d["mu_bar"] - S.MU_BAR_PRINTED) < 2.0,
              f"with Q0 = I/||M0||_F = {1 / np.linalg.norm(d['M0']):.2f} I (M0 normalised): "
              f"{mb_s:.1f}; Q0 = {q98:.2f} I gives 98.3 (Q0 is not printed). mu = 35 < mu_bar "
              "in every reading",
              reason=f"{d['mu_bar']:.1f} with Q0 = I; the printed 98.3 needs Q0 = {q98:.2f} I, "
              "and the thesis does not print Q0", **des),
        Claim("c of (4.32), Lambda_bar = 1.5, mu = 35, Q0 = I", c_I, S.C_PRINTED,
              abs(c_I - S.C_PRINTED) < 1.0,
              f"with Q0 = I/||M0||_F: {c_s:.2f}; with Q0 = {q98:.2f} I (mu_bar = 98.3): "
              f"{c_98:.2f}. c = lambda_min(Q0) - mu ||N (I - Lambda) "
              "N^T|| (the sign Theorem 4.3.1 needs); with Q0 = I, c < 0: the theorem's "
              "condition fails",
              reason=f"{c_I:.2f} with Q0 = I (c < 0: Theorem 4.3.1's condition fails), "
              f"{c_98:.2f} with the Q0 that reproduces mu_bar = 98.3; neither is the printed "
              f"{S.C_PRINTED:g}", **des),
        Claim("surrogate: nominal loop's stability boundary in k (eigenvalues)", k_nom,
              "Fig. 28: goes unstable", np.isfinite(k_nom) and k_nom < K_DEFAULT,
              f"simulated ({T_ADAPTIVE:g} s, grid step 0.05): first stopped run at k = "
              f"{sim_nom:g}. Fig. 28's claim holds only for k > {k_nom:.3f}; on the "
              f"41-surrogate (4-state rigid part) the boundary is {k_nom41:.3f}", figures=(28,),
              **sur),
        Claim(f"Fig. 28 nominal, k = {K_DEFAULT:g}: status", _status_name(f28["status"]),
              "unable to track, goes unstable", f28["status"] != 0,
              f"stopped at t = {f28['t_div']:.1f} s", **sur),
        Claim(f"Fig. 29 adaptive (2.23), k = {K_DEFAULT:g}: status",
              _status_name(f29["status"]), "adequate tracking", f29["status"] == 0,
              f"stopped at t = {f29['t_div']:.1f} s: the adaptive loop diverges faster than "
              f"the nominal one (t = {f28['t_div']:.1f} s)",
              reason="on the surrogate the adaptive loops tolerate less coupling than the "
              "nominal one: no k of the sweep where it restores tracking", **sur),
        Claim("surrogate: couplings k of the grid where nominal diverges and adaptive (2.23) "
              "does not", str(rescued), "the adaptive element restores stability",
              len(rescued) > 0,
              f"bounded up to k = {_stable_range_end(K_GRID, st_ad):g} (adaptive (2.23)), "
              f"{_stable_range_end(K_GRID, st_ad4):g} (law (4.18)-(4.19)), "
              f"{_stable_range_end(K_GRID, st_nom):g} (nominal) over {T_ADAPTIVE:g} s. On the "
              f"41-surrogate: adaptive {_stable_range_end(K_GRID, st_ad41):g}, nominal "
              f"{_stable_range_end(K_GRID, st_nom41):g}: the adaptive loops tolerate less "
              "coupling than the nominal one", figures=(29,), **sur),
        Claim("adaptive (2.23) with the modes off (k = 0, the 9-state model): max |h - h_m|",
              _err(f29_k0), None, True,
              f"nominal alone on the 9-state model: {_err(f27):.4f}. The 9-state output rows "
              "1-2 are not the observer's [u/U0, alpha], so y - C x_hat is never 0 and the "
              "element adapts to that mismatch", **sur),
        Claim("41-surrogate, k = 1: status with the printed L, M and a q-measuring plant "
              "(alpha-measuring: consistent)",
              f"{_status_name(mixed['status'])} ({_status_name(consistent['status'])})", None,
              True, "L and M were computed for alpha (above): with the text's q they do not "
              "belong to the measured output, and the adaptive loop "
              + ("diverges" if mixed["status"] else "stays bounded"), **sur),
        Claim("41-surrogate, k = 1.5: adaptive (2.23) status for gamma = 1000 / 10 / 0.1",
              " / ".join(_status_name(r["status"]) for r in by_gamma.values()), None, True,
              "with a large gamma the sigma-mu law acts as the static output-error feedback "
              "u_ad ~ 2 mu y_tilde, whatever gamma; only a small gamma avoids it", **sur),
    ]  # fmt: skip
    return FigureReport("28-29", paths, claims)


def q0_for_mu_bar(d, target: float = S.MU_BAR_PRINTED) -> float:
    """The q of Q0 = q I at which mu_bar (printed M) equals `target` (bisection in log q; mu_bar
    decreases as q grows)."""
    f = lambda q: design.mu_bar(d["Ae"], d["B"], d["M"] @ d["C"], q * np.eye(6))  # noqa: E731
    lo, hi = 1e-2, 1e4
    for _ in range(60):
        mid = float(np.sqrt(lo * hi))
        lo, hi = (mid, hi) if f(mid) > target else (lo, mid)
    return hi


def _c_432(d, Q0, mu=35.0, lam=1.5):
    """c of (4.32) (`design.theorem_431_c`) for the design `d` and Q0."""
    Ce = d["M"] @ d["C"]
    P = design.solve_pdre(d["Ae"], d["B"], Ce, Q0, mu)
    N = Ce.T - P @ d["B"]
    return design.theorem_431_c(Q0, N, lam, mu)


# ------------------------------------------------------------------------------------------
# Figs. 30–35: noise, the filtered law and the input uncertainty, at K_BOUNDED
# ------------------------------------------------------------------------------------------


def _rms_err(run, t0=10.0):
    sel = run["t"] >= t0
    return float(np.sqrt(np.mean((run["h"][sel] - run["h_m"][sel]) ** 2)))


def _noise_claims(fig_u, fig_f, unf, fil, clean, where, extra_note="", at_k0=None):
    """The noise claims of a pair of figures: unfiltered noisy vs filtered noisy runs
    (`at_k0`: the same pair of batches with the modes switched off, for the sensitivity)."""
    clean_uad = clean["extra"]["hp_uad"]
    su = {n: _mean(unf, n) for n in ("hp_uad", "hp_W", "hp_u")}
    sf = {n: _mean(fil, n) for n in ("hp_uad", "hp_W", "hp_u")}
    n_bad = sum(r["status"] != 0 for r in unf + fil)
    e_u = float(np.mean([_rms_err(r) for r in unf]))
    e_f = float(np.mean([_rms_err(r) for r in fil]))
    e_c = _rms_err(clean)
    sur = dict(surrogate=True, substitute=_k_substitute(K_BOUNDED))
    k0 = {"hp_uad": "", "hp_W": ""}
    if at_k0 is not None:
        for n in k0:
            k0[n] = f"; at k = 0: {_mean(at_k0[1], n) / _mean(at_k0[0], n):.3f}"
    return [
        Claim(
            f"Fig. {fig_u}: high-pass RMS of u_ad, unfiltered (seed mean)",
            su["hp_uad"],
            "extremely noisy",
            su["hp_uad"] > 10 * clean_uad,
            f"noise-free run: {clean_uad:.2e}; {where}; {n_bad} of {2 * N_SEEDS} noisy runs "
            f"stopped",
            **sur,
        ),
        Claim(
            f"Fig. {fig_f}/{fig_u}: high-pass RMS of u_ad, filtered / unfiltered",
            sf["hp_uad"] / su["hp_uad"],
            "considerably less noisy",
            sf["hp_uad"] / su["hp_uad"] < 0.5,
            f"{sf['hp_uad']:.3g} / {su['hp_uad']:.3g}; above {HP_CUTOFF_HZ:g} Hz{k0['hp_uad']}",
            **sur,
        ),
        Claim(
            f"Fig. {fig_f}/{fig_u}: high-pass RMS of W, filtered / unfiltered",
            sf["hp_W"] / su["hp_W"],
            "weights considerably less noisy",
            sf["hp_W"] / su["hp_W"] < 0.5,
            f"{sf['hp_W']:.3g} / {su['hp_W']:.3g}{k0['hp_W']}",
            **sur,
        ),
        Claim(
            f"Fig. {fig_f}/{fig_u}: high-pass RMS of the control u, filtered / unfiltered",
            sf["hp_u"] / su["hp_u"],
            None,
            True,
            f"{sf['hp_u']:.4g} / {su['hp_u']:.4g}; unfiltered, u_ad's high-pass RMS is "
            f"{su['hp_uad'] / su['hp_u']:.2f} of u's",
            **sur,
        ),
        Claim(
            f"Fig. {fig_f}: RMS |h - h_m| over t >= 10 s, filtered / noise-free",
            e_f / e_c,
            "tracking essentially the same",
            abs(e_f / e_c - 1.0) < 0.2,
            f"filtered {e_f:.4g}, unfiltered {e_u:.4g}, noise-free {e_c:.4g} ft. The noise "
            f"is v_k ~ N(0, PSD/dt) at dt = 0.004 s (the thesis gives no noise sample time)"
            f"{extra_note}",
            **sur,
        ),
    ]


def _k_substitute(k) -> str:
    return (
        f"surrogate coupling k = {k:g} (the adaptive loops diverge at the default "
        f"k = {K_DEFAULT:g})"
    )


def reproduce_fig30_31(out_dir) -> FigureReport:
    """Figs. 30–31: sensor noise (PSD 1e-3 on u/U0 and q), law (2.23) vs filtered (3.1)."""
    k = K_BOUNDED
    s_unf = flexible_uav(chapter=3, filtered=False, coupling=k)
    s_fil = flexible_uav(chapter=3, filtered=True, tau=0.1, coupling=k)
    unf, fil = _seeds(s_unf, T_ADAPTIVE), _seeds(s_fil, T_ADAPTIVE)
    at_k0 = [_seeds(x.replace(coupling=0.0), T_ADAPTIVE) for x in (s_unf, s_fil)]
    clean = _unpack(simulate(flexible_uav(coupling=k), T_ADAPTIVE, save_every=SAVE_EVERY,
                             metrics=NOISE_METRICS))  # fmt: skip
    on = f"45-state surrogate, k = {k:g}"
    paths = [_plot_adaptive(unf[0], out_dir, "fig30", legend_title=on),
             _plot_adaptive(fil[0], out_dir, "fig31", legend_title=on)]  # fmt: skip
    where = f"surrogate at k = {k:g} (the adaptive loops diverge at k = {K_DEFAULT:g})"
    claims = _noise_claims(30, 31, unf, fil, clean, where, at_k0=at_k0)
    return FigureReport("30-31", paths, claims)


def reproduce_fig32_35(out_dir) -> FigureReport:
    """Figs. 32–35: Λ = diag(1.5, 0.8, 1.3); (4.18)–(4.19) with γ_W2 = 0 and 10; output noise
    PSD 1e-7 with and without the filter (τ = 0.1)."""
    k = K_BOUNDED
    s32 = flexible_uav(chapter=4, gamma_W2=0.0, coupling=k)
    f32 = _run(s32, T_ADAPTIVE)
    e32_k0 = _rms_err(_run(s32.replace(coupling=0.0), T_ADAPTIVE))
    f33 = _unpack(simulate(flexible_uav(chapter=4, coupling=k), T_ADAPTIVE,
                           save_every=SAVE_EVERY, metrics=NOISE_METRICS))  # fmt: skip
    nom = _run(flexible_uav(chapter=4, adaptive=False, coupling=k), T_ADAPTIVE)
    ref = _run(flexible_uav(chapter=4, Lambda=(1.0, 1.0, 1.0), coupling=k), T_ADAPTIVE)
    s_unf = flexible_uav(chapter=4, noise=True, coupling=k)
    s_fil = flexible_uav(chapter=4, noise=True, filtered=True, tau=0.1, coupling=k)
    unf, fil = _seeds(s_unf, T_ADAPTIVE), _seeds(s_fil, T_ADAPTIVE)
    at_k0 = [_seeds(x.replace(coupling=0.0), T_ADAPTIVE) for x in (s_unf, s_fil)]
    fil1 = _seeds(flexible_uav(chapter=4, noise=True, filtered=True, tau=0.1, coupling=k,
                               mu_divisor=1.0), T_ADAPTIVE)  # fmt: skip
    e1 = float(np.mean([_rms_err(r) for r in fil1]))
    r1 = _mean(fil1, "hp_uad") / _mean(unf, "hp_uad")
    edge = simulate(s_fil.replace(coupling=2 * k), T_ADAPTIVE, jax.random.key(0),
                    save=False).metrics  # (how close k is to the edge)  # fmt: skip
    edge = dict(status=int(edge.status), t_div=float(edge.t_diverged))
    note35 = (
        f". With the divisor mu of (4.18)-(4.19) in the filtered laws too (they print "
        f"2 mu): tracking RMS {e1:.4g} ft, u_ad ratio {r1:.3f}: the printed 2 mu halves "
        f"the mu-term and the loop oscillates. At k = {2 * k:g} the filtered law "
        + (f"stops ({_status_name(edge['status'])} at t = {edge['t_div']:.1f} s)"
           if edge["status"] else "stays bounded")
    )  # fmt: skip
    on = f"45-state surrogate, k = {k:g}"
    paths = [_plot_adaptive(run, out_dir, f"fig{n}", legend_title=on)
             for n, run in ((32, f32), (33, f33), (34, unf[0]), (35, fil[0]))]  # fmt: skip
    e32, e33, en, er = (_rms_err(r) for r in (f32, f33, nom, ref))
    sur = dict(surrogate=True, substitute=_k_substitute(k))
    where = f"surrogate at k = {k:g}"
    claims = [
        Claim("Fig. 32 (gamma_W2 = 0), Lambda = diag(1.5, 0.8, 1.3): status",
              _status_name(f32["status"]), "not robust to input uncertainty; unstable (5.1)",
              f32["status"] != 0 or e32 > 2 * e33,
              f"RMS |h - h_m| over t >= 10 s: {e32:.4g} ft (Fig. 33: {e33:.4g}; nominal with "
              f"the same Lambda: {en:.4g}; the same law with Lambda = I: {er:.4g}; at k = 0: "
              f"{e32_k0:.4g})", reason="bounded, no worse than Fig. 33: the integrator of the "
              "nominal loop already absorbs Lambda", **sur),
        Claim("Fig. 33 (gamma_W2 = 10): RMS |h - h_m| over t >= 10 s, relative to the nominal "
              "loop with the same Lambda", e33 / en, "adequate performance",
              f33["status"] == 0 and e33 <= en,
              f"{e33:.4g} vs {en:.4g} ft. Not through W2: with gamma_W2 = 0 (Fig. 32) the "
              f"error is {e32:.4g} ft ({100 * (e33 / e32 - 1):+.1f} % with W2 adapting); the "
              "gain over the nominal loop is W1's (its W2 basis: sigmoids of x_hat, potential "
              "1/50, as 5.5 prints it)", **sur),
        *_noise_claims(34, 35, unf, fil, f33, where, note35, at_k0=at_k0),
    ]  # fmt: skip
    return FigureReport("32-35", paths, claims)
