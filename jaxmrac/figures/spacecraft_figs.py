r"""Thesis Figs. 13–25 (flexible spacecraft: §2.5, §3.5, §4.4, §4.6).

Each reproduction runs the public API (`jaxmrac.scenarios.spacecraft`, `jaxmrac.simulate`),
saves the figures and returns the numbers behind the thesis' statements. Errors are in the
quaternion vector part $q$ (dimensionless; the command is $r = [-0.5, -0.2, 0.8]$).

- Figs. 13–16 (Ch. 2, 200 s): nominal on the rigid nonlinear model loses the command and
  tumbles (from t ≈ 50 s); the delay-line law tracks the reference model, rigid and flexible;
  the Kim et al. observer-state law loses the command once the flexible modes grow
  (t ≈ 120 s). All four reproduce.
- Figs. 17–18 (Ch. 3, noise, 100 s, 4 seeds): the unfiltered law puts the noise into $u_{ad}$
  and $\hat W$; the τ = 0.5 filter cuts the high-pass (> 1 Hz) RMS of $u_{ad}$ and $\hat W$ by
  ≈ 5× and ≈ 8×. Reproduces; tracking under noise is worse than without noise (numbers).
- Figs. 19–23 (Ch. 4, 100 s): with the exact model inversion (4.50)–(4.51) the *nominal*
  loop on the nonlinear flexible model does **not** diverge (Fig. 20 does not reproduce), the
  γ_W2 = γ_d = 0 law is **not** visibly hurt by Λ = diag(1.2, 0.6, 1.2) (Fig. 22's claim does not
  reproduce) and γ_d = 10, γ_W2 = 5 does not bring the response closer to Fig. 19 (Fig. 23's
  claim does not reproduce). With the inversion linearised at $\bar Q_e = I$ the nominal does
  tumble, but then the adaptive designs of Figs. 21–23 tumble too. M₀, μ̄ and c of (4.32) differ
  from the printed values.
- Figs. 24–25 (Ch. 4, noise, 100 s, 4 seeds): the τ = 0.3 filter cuts the high-pass RMS of
  $u_{ad}$ and $\hat W$ (reproduces).
"""

from __future__ import annotations

import jax
import numpy as np
import scipy.signal

from .. import design
from ..scenarios import LAMBDA_FIG22, spacecraft, spacecraft_design
from ..sim import simulate, simulate_batch
from ._plot import figure, save
from ._report import Claim, FigureReport

T_CH2 = 200.0
T_NOISE = 100.0
T_CH4 = 100.0
N_SEEDS = 4
HP_CUTOFF_HZ = 1.0  # "high-pass part": above the loop (< 0.1 Hz) and mode (< 0.3 Hz) bands
TUMBLE = 0.5  # |y - y_m| above this: the command is lost (|q| <= 1 bounds the state itself)
AXES = ("q1", "q2", "q3")


# ------------------------------------------------------------------------------------------
# running and measuring
# ------------------------------------------------------------------------------------------


def _whole(system):
    """The figures show each response whole, as the thesis does (Figs. 13 and 15 lose the
    command): no tracking-error bound (the scenario's default flags 60° off the reference)."""
    return system.replace(error_bound=float("inf"))


def _run(system, T, key=None, save_every=10):
    res = simulate(_whole(system), T, key=key, save_every=save_every)
    return _unpack(res)


def _unpack(res, i=None):
    pick = (lambda x: np.asarray(x)) if i is None else (lambda x: np.asarray(x[i]))
    x = pick(res.x)
    return dict(
        t=pick(res.t),
        y=pick(res.y_r),
        y_meas=pick(res.y),
        y_m=pick(res.y_m),
        r=pick(res.r),
        u=pick(res.u),
        u_ad=pick(res.u_ad),
        omega=x[:, 4:7],
        eta=x[:, 7:10],
        W=[pick(w).reshape(len(pick(res.t)), -1) for w in res.W],
        diverged=bool(pick(res.metrics.diverged)),
        t_div=float(pick(res.metrics.t_diverged)),
        rate_rms=float(pick(res.metrics.control_rate_rms)),
    )


def _seeds(system, T):
    """`N_SEEDS` noisy runs (keys 0 … N_SEEDS-1), full-rate histories, one batch."""
    keys = jax.vmap(jax.random.key)(np.arange(N_SEEDS))
    res = simulate_batch(_whole(system), T, keys, save=True)
    return [_unpack(res, i) for i in range(N_SEEDS)]


def _err(run, ref=None, t0=0.0):
    """max over t >= t0 of |y - ref|_inf (ref: the run's reference model by default)."""
    ref = run["y_m"] if ref is None else ref
    sel = run["t"] >= t0
    return float(np.max(np.abs(run["y"][sel] - ref[sel])))


def _rms_err(run, ref=None, t0=0.0):
    ref = run["y_m"] if ref is None else ref
    sel = run["t"] >= t0
    return float(np.sqrt(np.mean((run["y"][sel] - ref[sel]) ** 2)))


def _first_exceed(run, level, ref=None):
    ref = run["y_m"] if ref is None else ref
    e = np.max(np.abs(run["y"] - ref), axis=1)
    idx = np.nonzero(e > level)[0]
    return float(run["t"][idx[0]]) if idx.size else float("inf")


def _highpass_rms(x, dt):
    """RMS of the part of `x` above `HP_CUTOFF_HZ` (4th-order Butterworth, zero phase)."""
    b, a = scipy.signal.butter(4, HP_CUTOFF_HZ, "high", fs=1.0 / dt)
    return float(np.sqrt(np.mean(scipy.signal.filtfilt(b, a, x, axis=0) ** 2)))


def _noise_stats(runs, dt):
    """Seed-mean of the high-pass RMS of u_ad, of all weights, of u, and the control-rate RMS."""
    uad = [_highpass_rms(r["u_ad"], dt) for r in runs]
    u = [_highpass_rms(r["u"], dt) for r in runs]
    W = [_highpass_rms(np.concatenate(r["W"], axis=1), dt) if r["W"] else 0.0 for r in runs]
    rate = [r["rate_rms"] for r in runs]
    return dict(
        uad=np.mean(uad), W=np.mean(W), u=np.mean(u), rate=np.mean(rate), uad_all=uad, W_all=W
    )


# ------------------------------------------------------------------------------------------
# plotting
# ------------------------------------------------------------------------------------------


#: axis labels, with their units: the torque of Ch. 2–3 (J in kg m², (2.77)) and the
#: pseudo-control of Ch. 4 (ż₂ = Λu₁, z₂ = Q̄ω in rad/s); the weights multiply dimensionless
#: basis functions, so they carry the unit of the input (D̂ multiplies u_r: dimensionless)
U_TORQUE = "torque u (N m)"
U_PSEUDO = "pseudo-control $u_1$ (rad/s²)"
NOISE_CH2 = dict(u_label=U_TORQUE, uad_label="$u_{ad}$ (N m)", w_label="weights $\\hat W$ (N m)")
NOISE_CH4 = dict(u_label=U_PSEUDO, uad_label="$u_{ad}$ (rad/s²)",
                 w_label="$\\hat W_1, \\hat W_2$ (rad/s²), $\\hat D$ (–)")  # fmt: skip


def _plot_response(run, out_dir, name, *, ref=None, ref_label="reference model", u_label=U_TORQUE):
    fig, (ax1, ax2) = figure(2, 1, sharex=True, figsize=(8.0, 6.0))
    ref_y = run["y_m"] if ref is None else ref
    for i, c in enumerate(("C0", "C1", "C2")):
        ax1.plot(run["t"], run["y"][:, i], color=c, label=AXES[i])
        ax1.plot(run["t"], ref_y[:, i], color=c, ls="--", lw=1, label=f"{ref_label} {AXES[i]}")
    ax1.set_ylabel("attitude q (–)")
    ax1.legend(fontsize=7, ncol=2, loc="center right")
    ax1.grid(True, alpha=0.3)
    ax2.plot(run["t"], run["u"], lw=1)
    ax2.set_ylabel(u_label)
    ax2.set_xlabel("t (s)")
    ax2.grid(True, alpha=0.3)
    return save(fig, out_dir, name)


def _plot_noise(run, out_dir, name, *, u_label, uad_label, w_label):
    fig, axs = figure(4, 1, sharex=True, figsize=(8.0, 8.0))
    for i, c in enumerate(("C0", "C1", "C2")):
        axs[0].plot(run["t"], run["y"][:, i], color=c, label=f"{AXES[i]} (reference: dashed)")
        axs[0].plot(run["t"], run["y_m"][:, i], color=c, ls="--", lw=1)
    axs[0].set_ylabel("attitude q (–)")
    axs[0].legend(fontsize=7, loc="lower right")
    dense = dict(rasterized=True)  # noisy full-rate traces: pixels in a PDF/SVG, axes vector
    axs[1].plot(run["t"], run["u"], lw=0.5, **dense)
    axs[1].set_ylabel(u_label)
    axs[2].plot(run["t"], run["u_ad"], lw=0.5, **dense)
    axs[2].set_ylabel(uad_label)
    axs[3].plot(run["t"], np.concatenate(run["W"], axis=1), lw=0.3, **dense)
    axs[3].set_ylabel(w_label)
    axs[3].set_xlabel("t (s)")
    for ax in axs:
        ax.grid(True, alpha=0.3)
    return save(fig, out_dir, name)


# ------------------------------------------------------------------------------------------
# Figs. 13–16
# ------------------------------------------------------------------------------------------


def reproduce_fig13_16(out_dir) -> FigureReport:
    """Figs. 13–16: Ch. 2 nominal / delay-line / Kim et al. on the rigid and flexible model."""
    T = T_CH2
    f13 = _run(spacecraft(2, rigid=True, adaptive=False), T)
    f13_lin = _run(spacecraft(2, rigid=True, linear=True, adaptive=False), T)
    f14 = _run(spacecraft(2, rigid=True), T)
    f15 = _run(spacecraft(2, basis="observer-states"), T)
    f16 = _run(spacecraft(2), T)
    paths = [_plot_response(run, out_dir, f"fig{n}") for n, run in
             ((13, f13), (14, f14), (15, f15), (16, f16))]  # fmt: skip
    d = spacecraft_design(2)
    mb = design.mu_bar(d["Ae"], d["B"], d["C"], np.eye(6))
    e13 = _err(f13, t0=T / 2)
    e15 = _err(f15, t0=T / 2)
    # the reference model's DC gain -C A_m^-1 B K_r must be the identity (zero steady-state
    # error to a constant command)
    dc_gain = -np.asarray(d["C"]) @ np.linalg.solve(np.asarray(d["Am"]), np.asarray(d["B"]))
    dc_err = float(np.max(np.abs(dc_gain @ np.asarray(d["Kr"]) - np.eye(3))))
    claims = [
        Claim(
            "mu_bar for M = I3 (Lemma 2.2.1)",
            mb,
            14160,
            abs(mb - 14160) / 14160 < 1e-3,
            design=True,
        ),
        Claim(
            "Kr giving zero steady-state error",
            float(d["Kr"][0, 0]),
            "-(C_r A_m B)^-1",
            dc_err < 1e-9,
            f"Kr = -(C A_m^-1 B)^-1 = 31.62 I3 (the DC gain -C A_m^-1 B Kr is I3 to {dc_err:.0e}); "
            "the printed -(C_r A_m B)^-1 is -2J (a negative gain), read as a typo",
            design=True,
        ),
        Claim(
            "Fig. 13 nominal, rigid: max |q - q_m| over t in [100, 200] s",
            e13,
            "goes unstable",
            e13 > TUMBLE,
            f"the command is lost at t = {_first_exceed(f13, 0.2):.1f} s (|q - q_m| > 0.2) and "
            f"the body tumbles (max |omega| = {np.abs(f13['omega']).max():.1f} rad/s); |q| <= 1 "
            f"keeps the state bounded, so the divergence flag is not the test",
        ),
        Claim(
            "Fig. 13 cause: the same nominal on the linearised rigid model, max |q - q_m| (t > 50 s)",
            _err(f13_lin, t0=50.0),
            "instability due to the nonlinearity (q x omega)",
            _err(f13_lin, t0=50.0) < 1e-2,
        ),
        Claim(
            "Fig. 14 delay-line, rigid: max |q - q_m| over t >= 50 s (transient max)",
            _err(f14, t0=50.0),
            "adequate tracking",
            _err(f14, t0=50.0) < 0.02,
            f"transient max {_err(f14):.3f}; at t = 200 s {np.abs(f14['y'][-1] - f14['y_m'][-1]).max():.1e}",
        ),
        Claim(
            "Fig. 15 Kim et al., flexible: max |q - q_m| over t in [100, 200] s",
            e15,
            "unable to track, ultimately unstable",
            e15 > TUMBLE,
            f"|q - q_m| > 0.2 from t = {_first_exceed(f15, 0.2):.1f} s; max |eta| = "
            f"{np.abs(f15['eta']).max():.1f} (flexible modes grow)",
        ),
        Claim(
            "Fig. 16 delay-line, flexible: max |q - q_m| over t >= 50 s",
            _err(f16, t0=50.0),
            "adequate tracking without destabilising the modes",
            _err(f16, t0=50.0) < 0.02 and np.abs(f16["eta"]).max() < 1.0,
            f"transient max {_err(f16):.3f}; max |eta| = {np.abs(f16['eta']).max():.3f}",
        ),
    ]
    return FigureReport("13-16", paths, claims)


# ------------------------------------------------------------------------------------------
# Figs. 17–18
# ------------------------------------------------------------------------------------------


def reproduce_fig17_18(out_dir) -> FigureReport:
    """Figs. 17–18: Ch. 3, attitude noise PSD 2e-4; law (2.23) vs filtered law (3.1), τ = 0.5."""
    T = T_NOISE
    unf = _seeds(spacecraft(3, filtered=False), T)
    fil = _seeds(spacecraft(3, filtered=True, tau=0.5), T)
    clean = _run(spacecraft(2), T)
    dt = 0.005
    su, sf = _noise_stats(unf, dt), _noise_stats(fil, dt)
    paths = [_plot_noise(unf[0], out_dir, "fig17", **NOISE_CH2),
             _plot_noise(fil[0], out_dir, "fig18", **NOISE_CH2)]  # fmt: skip
    e_unf = [_err(r, t0=50.0) for r in unf]
    e_fil = [_err(r, t0=50.0) for r in fil]
    rms_unf = [_rms_err(r, t0=50.0) for r in unf]
    rms_fil = [_rms_err(r, t0=50.0) for r in fil]
    claims = [
        Claim(
            "Fig. 17: high-pass RMS of u_ad, unfiltered law (seed mean)",
            su["uad"],
            "control signal extremely noisy",
            su["uad"] > 10 * _highpass_rms(clean["u_ad"], 10 * dt),
            f"noise-free run: {_highpass_rms(clean['u_ad'], 10 * dt):.2e}; seeds "
            f"{np.round(su['uad_all'], 2).tolist()}",
        ),
        Claim(
            "Fig. 18/17: high-pass RMS of u_ad, filtered / unfiltered",
            sf["uad"] / su["uad"],
            "effect of noise in the control greatly reduced",
            sf["uad"] / su["uad"] < 0.5,
            f"{sf['uad']:.3g} / {su['uad']:.3g}; cut-off {HP_CUTOFF_HZ} Hz",
        ),
        Claim(
            "Fig. 18/17: high-pass RMS of W, filtered / unfiltered",
            sf["W"] / su["W"],
            "particularly evident in the weights",
            sf["W"] / su["W"] < 0.5,
            f"{sf['W']:.3g} / {su['W']:.3g}",
        ),
        Claim(
            "Fig. 18/17: high-pass RMS of the control u, filtered / unfiltered",
            sf["u"] / su["u"],
            "effect of sensor noise in the control greatly reduced",
            sf["u"] / su["u"] < 0.5,
            f"{sf['u']:.3g} / {su['u']:.3g}; RMS control rate {sf['rate']:.3g} / "
            f"{su['rate']:.3g} per s",
        ),
        Claim(
            "Fig. 18: RMS |q - q_m| over t >= 50 s, filtered (unfiltered; noise-free)",
            float(np.mean(rms_fil)),
            "performance similar to Chapter 2",
            bool(np.mean(rms_fil) < np.mean(rms_unf)),
            f"unfiltered {np.mean(rms_unf):.4f}, noise-free {_rms_err(clean, t0=50.0):.1e}; "
            f"max over t >= 50 s: filtered {np.mean(e_fil):.3f}, unfiltered {np.mean(e_unf):.3f}. "
            "Both track with a noise-induced error well above the noise-free run's",
        ),
    ]
    return FigureReport("17-18", paths, claims)


# ------------------------------------------------------------------------------------------
# Figs. 19–23
# ------------------------------------------------------------------------------------------


def _c_431(mu=3.0, lam_max=1.5):
    r"""$c$ of (4.32) for the Ch. 4 design, $\Lambda = \bar\lambda I$, $Q_0 = I_6$: returns
    `(c, c_printed)`, `design.theorem_431_c` (the sign (4.31) needs) and the printed
    $\lambda_{min}(Q_0) + \mu\|N(I - \Lambda)N^T\|$."""
    d = spacecraft_design(4)
    Q0 = np.eye(6)
    M0 = design.optimal_output_map(d["C"], d["B"], d["Ae"], Q0)
    P = design.solve_pdre(d["Ae"], d["B"], M0 @ d["C"], Q0, mu)
    N = (M0 @ d["C"]).T - P @ d["B"]
    c = design.theorem_431_c(Q0, N, lam_max, mu)
    lmin = float(np.min(np.linalg.eigvalsh(Q0)))
    return c, 2.0 * lmin - c  # c = lmin - mu ||N (Lambda - I) N^T||


def reproduce_fig19_23(out_dir) -> FigureReport:
    """Figs. 19–23: Ch. 4 nominal and adaptive (γ_W2 = γ_d = 0 vs 5/10) with Λ."""
    T = T_CH4
    lam = LAMBDA_FIG22
    f19 = _run(spacecraft(4, linear=True, rigid=True, adaptive=False), T)
    y19 = f19["y"]
    f20 = _run(spacecraft(4, adaptive=False), T)
    nom_lam = _run(spacecraft(4, adaptive=False, Lambda=lam), T)
    f21 = _run(spacecraft(4, gamma_W2=0.0, gamma_d=0.0), T)
    f22 = _run(spacecraft(4, gamma_W2=0.0, gamma_d=0.0, Lambda=lam), T)
    f23 = _run(spacecraft(4, Lambda=lam), T)
    f23_div2 = _run(spacecraft(4, Lambda=lam, mu_divisor=2.0), T)
    f23_euler = _run(spacecraft(4, Lambda=lam, weight_rule="euler"), T)
    lin = dict(inversion="linearised")
    l20 = _run(spacecraft(4, adaptive=False, **lin), T)
    l21 = _run(spacecraft(4, gamma_W2=0.0, gamma_d=0.0, **lin), T)
    l22 = _run(spacecraft(4, gamma_W2=0.0, gamma_d=0.0, Lambda=lam, **lin), T)
    l23 = _run(spacecraft(4, Lambda=lam, **lin), T)
    ref = dict(ref=y19, ref_label="Fig. 19 response", u_label=U_PSEUDO)
    paths = [
        _plot_response(f19, out_dir, "fig19", u_label=U_PSEUDO),
        *(_plot_response(run, out_dir, f"fig{n}", **ref)
          for n, run in ((20, f20), (21, f21), (22, f22), (23, f23))),
        # Fig. 20 with the inversion linearised (Qbar = I): the reading under which it diverges
        _plot_response(l20, out_dir, "fig20_linearised_inversion", **ref),
    ]  # fmt: skip
    dev = {k: _err(v, ref=y19) for k, v in dict(f20=f20, f21=f21, f22=f22, f23=f23).items()}
    rms = {k: _rms_err(v, ref=y19) for k, v in dict(f21=f21, f22=f22, f23=f23).items()}
    d = spacecraft_design(4)
    M0 = design.optimal_output_map(d["C"], d["B"], d["Ae"], np.eye(6))
    mb = design.mu_bar(d["Ae"], d["B"], M0 @ d["C"], np.eye(6))
    c_minus, c_printed = _c_431(3.0, 1.5)
    uad23 = float(np.abs(f23["u_ad"]).max())
    lin_dev = {
        k: _err(v, ref=y19, t0=T / 2) for k, v in dict(l20=l20, l21=l21, l22=l22, l23=l23).items()
    }
    claims = [
        Claim("M0 of (2.29)", float(M0[0, 0]), "-0.9659 I3", abs(M0[0, 0] + 0.9659) < 1e-3,
              f"computed {np.round(np.diag(M0), 5).tolist()} (off-diagonal < 1e-9)",
              reason="with the Kalman gain as specified A_e is block-diagonal with identical "
              "2 x 2 blocks and M0 = -I3 exactly: the design differs in a detail the thesis "
              "does not print", design=True),
        Claim("mu_bar for M = M0", mb, 5.42, abs(mb - 5.42) < 0.01,
              reason="M0 differs (above); with M = -0.9659 I3 instead, mu_bar = 5.30, not 5.42 "
              "either", design=True),
        Claim("c of (4.32), mu = 3, lambda_max = 1.5", c_minus, 0.6991,
              abs(c_minus - 0.6991) < 1e-3,
              f"c = lambda_min(Q0) - mu ||N (Lambda - I) N^T||; the printed '+' sign gives "
              f"{c_printed:.4f}; either way c > 0 (Theorem 4.3.1 holds)",
              reason=f"{c_minus:.4f} with the sign (4.31) needs, {c_printed:.4f} with the "
              "printed '+': neither is 0.6991 (M0 and mu_bar differ too); either way c > 0",
              design=True),
        Claim("Fig. 19 linear rigid nominal: max |q - q_m|", _err(f19), "adequate tracking",
              _err(f19) < 5e-3,
              "differs from the exact reference model only by the Euler observer rule"),
        Claim("Fig. 20 nominal, nonlinear flexible: max |q - q_19|", dev["f20"], "goes unstable",
              dev["f20"] > TUMBLE,
              f"with the exact inversion u = J Qbar^-1 u1 the nominal tracks (|q - q_19| = "
              f"{_err(f20, ref=y19, t0=50.0):.1e} after 50 s). With the inversion linearised "
              f"(Qbar = I) it tumbles: max |q - q_19| over [50, 100] s = {lin_dev['l20']:.2f}",
              reason="with the exact model inversion (4.50)-(4.51) the nominal loop tracks; the "
              "linearised inversion that makes it tumble makes Figs. 21-23 tumble too"),
        Claim("Fig. 21 adaptive (gamma_W2 = gamma_d = 0), Lambda = I: max |q - q_19|",
              dev["f21"], "adaptive to nonlinearity, robust to the flexible modes",
              dev["f21"] < 0.1,
              f"RMS {rms['f21']:.4f}; but the nominal alone already gives {dev['f20']:.4f}: "
              f"the adaptive part is small (max |u_ad| = {np.abs(f21['u_ad']).max():.3f})"),
        Claim("Fig. 22 adaptive (gamma_W2 = gamma_d = 0), Lambda = diag(1.2, 0.6, 1.2): "
              "max |q - q_19|", dev["f22"], "not robust to input uncertainty",
              dev["f22"] > 2 * dev["f21"],
              f"RMS {rms['f22']:.4f} (Fig. 21: {rms['f21']:.4f}); it still converges "
              f"(|q - q_19| = {_err(f22, ref=y19, t0=50.0):.1e} after 50 s); nominal alone "
              f"with the same Lambda: {_err(nom_lam, ref=y19):.4f}",
              reason="Lambda does not visibly hurt it: the nominal loop's implicit integrator "
              "(z1' = z2/2) and the LQR margins absorb Lambda in [0.6, 1.2]"),
        Claim("Fig. 23 (gamma_d = 10, gamma_W2 = 5): max |q - q_19|, relative to Fig. 22",
              dev["f23"] / dev["f22"], "nearly the same as Fig. 19 (recovers nominal)",
              dev["f23"] < dev["f22"],
              f"max |q - q_19| = {dev['f23']:.4f} vs {dev['f22']:.4f} (RMS {rms['f23']:.4f} vs "
              f"{rms['f22']:.4f}); close to Fig. 19 but no closer than without the new terms. "
              f"max |u_ad| = {uad23:.3f}. With mu_divisor = 2: {_err(f23_div2, ref=y19):.4f}",
              reason="close to Fig. 19, but no closer than Fig. 22 without the new terms: the "
              "D law's mu-term dominates and acts as an output-error feedback"),
        Claim("Fig. 23 with forward-Euler weights (core rule): diverges at t (s)",
              f23_euler["t_div"], None, True,
              "dt gamma_d u_r3^2 / mu = 0.005 * 10 * 25.3^2 / 3.2 = 10 > 2: Euler is unstable "
              "for (4.20) at dt = 0.005, hence the default weight_rule='zoh'"),
        Claim("linearised inversion: max |q - q_19| over [50, 100] s, Figs. 21 / 22 / 23",
              f"{lin_dev['l21']:.2f} / {lin_dev['l22']:.2f} / {lin_dev['l23']:.2f}",
              None, True, "under the reading that makes Fig. 20 unstable, no adaptive design "
              "recovers either"),
    ]  # fmt: skip
    return FigureReport("19-23", paths, claims)


# ------------------------------------------------------------------------------------------
# Figs. 24–25
# ------------------------------------------------------------------------------------------


def reproduce_fig24_25(out_dir) -> FigureReport:
    """Figs. 24–25: Ch. 4 with noise; (4.18)–(4.20) vs filtered (4.59)–(4.62), τ = 0.3."""
    T = T_NOISE
    lam = LAMBDA_FIG22
    unf = _seeds(spacecraft(4, Lambda=lam, noise=True), T)
    fil = _seeds(spacecraft(4, Lambda=lam, noise=True, filtered=True, tau=0.3), T)
    fil_same = _seeds(
        spacecraft(4, Lambda=lam, noise=True, filtered=True, tau=0.3, mu_divisor=1.0), T
    )
    nom = _seeds(spacecraft(4, Lambda=lam, noise=True, adaptive=False), T)
    y19 = _run(spacecraft(4, linear=True, rigid=True, adaptive=False), T, save_every=1)["y"]
    dt = 0.005
    su, sf, ss = _noise_stats(unf, dt), _noise_stats(fil, dt), _noise_stats(fil_same, dt)
    sn = _noise_stats(nom, dt)
    paths = [_plot_noise(unf[0], out_dir, "fig24", **NOISE_CH4),
             _plot_noise(fil[0], out_dir, "fig25", **NOISE_CH4)]  # fmt: skip
    dev = lambda runs: float(np.mean([_rms_err(r, ref=y19, t0=20.0) for r in runs]))
    claims = [
        Claim(
            "Fig. 25/24: high-pass RMS of u_ad, filtered / unfiltered",
            sf["uad"] / su["uad"],
            "effect of sensor noise on the control significantly reduced",
            sf["uad"] / su["uad"] < 0.5,
            f"{sf['uad']:.3g} / {su['uad']:.3g} (printed divisors: 1,1,1 vs 2,2,1); with the "
            f"same divisor 1 in both: {ss['uad'] / su['uad']:.3f}",
        ),
        Claim(
            "Fig. 25/24: high-pass RMS of W, filtered / unfiltered",
            sf["W"] / su["W"],
            "noise in the weights much smaller",
            sf["W"] / su["W"] < 0.5,
            f"{sf['W']:.3g} / {su['W']:.3g}; same divisor: {ss['W'] / su['W']:.3f}",
        ),
        Claim(
            "Fig. 25/24: high-pass RMS of the control u, filtered / unfiltered",
            sf["u"] / su["u"],
            "effect of sensor noise on the control signal significantly reduced",
            sf["u"] / su["u"] < 0.5,
            f"{sf['u']:.4g} / {su['u']:.4g}; nominal alone {sn['u']:.4g}: the noise in u comes "
            f"through the nominal loop (K_x x_hat, L = Kalman gain), which the filter does not "
            f"touch; u_ad's share is small. RMS control rate {sf['rate']:.4g} / {su['rate']:.4g}"
            f" per s (nominal {sn['rate']:.4g})",
            reason="the noise in u comes through the nominal loop (K_x x_hat, Kalman L), which "
            "the filter does not touch; it cuts only u_ad's small share",
        ),
        Claim(
            "Fig. 24: RMS |q - q_19| over t >= 20 s, unfiltered (filtered; nominal alone)",
            dev(unf),
            "adequate tracking",
            dev(unf) < 0.1,
            f"filtered {dev(fil):.4f}; nominal alone {dev(nom):.4f}",
        ),
    ]
    return FigureReport("24-25", paths, claims)
