"""Gradient tuning (jaxmrac.tuning) against random search and Optuna's TPE at equal budget.

    python benchmarks/bench_tuning.py --part gradient      # grad/forward ratios, both layouts,
                                                           # forward mode's cost per scalar
    python benchmarks/bench_tuning.py --part wing-rock     # the wing-rock tuning target
    python benchmarks/bench_tuning.py --part wing-rock-kappa  # the same with kappa tuned too
    python benchmarks/bench_tuning.py --part wing-rock-noise  # kappa tuned with sensor noise
    python benchmarks/bench_tuning.py --part spacecraft    # the tau/gamma trade-off curve
    python benchmarks/bench_tuning.py --quick              # everything, small

Budgets are counted in forward runs: a gradient step over n runs costs n x (the measured time
of a gradient over the time of a forward pass of the same batch, in this run). Random search
and TPE evaluate candidates on the same training runs; everything is reported on the same
fresh held-out runs (new uncertainty draws and noise keys). Writes a JSON file and figures.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jaxmrac as jm

jm.configure_cpu()
import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxmrac._json import plain  # noqa: E402
from jaxmrac.sim.sensors import BandLimitedWhiteNoise  # noqa: E402
from jaxmrac.tuning._tune import _Problem  # noqa: E402  (the timings of its compiled pieces)


def _time(f, *a, repeat=3):
    jax.block_until_ready(f(*a))
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(f(*a))
        ts.append(time.perf_counter() - t)
    return min(ts)


def _problem(system, names, t_final, samples, n, cost, layout="auto", bounds=None,
             mode="auto"):  # fmt: skip
    return _Problem(system, names, t_final, samples, n, 0, cost, None, bounds, None, None, None,
                    layout, None, mode)  # fmt: skip


def _gradient_cases():
    """(name, system, samples) of the gradient measurements: the wing rock (mu = 85) over the
    Delta scale, the Chapter 2 spacecraft over Lambda."""
    return [
        ("wing rock", jm.scenarios.wing_rock(mu=85.0), {"delta_gain": jm.montecarlo.uniform(0.8, 1.2)}),
        ("spacecraft ch. 2", jm.scenarios.spacecraft(chapter=2),
         {"Lambda": jm.montecarlo.uniform(0.8, 1.2)}),
    ]  # fmt: skip


def gradient_ratios(quick):
    """One gradient (gamma, mu) of a 64-run batch against the forward pass of the same batch:
    reverse and forward mode, both layouts, two scenarios."""
    out = []
    T = 5.0 if quick else 30.0
    for name, system, samples in _gradient_cases():
        for mode in ("reverse", "forward"):
            for layout in ("trailing", "vmap"):
                prob = _problem(system, ("gamma", "mu"), T, samples, 64, jm.tuning.Cost(),
                                layout, mode=mode)  # fmt: skip
                batch = prob.batch(0, 64)
                z = jax.device_put(prob.z0, prob.replicated)
                f = prob.forward_loss(64)  # the fastest forward pass (auto layout)
                g = jax.jit(prob.value_and_grad)
                t0 = time.perf_counter()
                jax.block_until_ready(g(z, batch))
                compile_g = time.perf_counter() - t0
                tf, tg = _time(f, z, batch), _time(g, z, batch)
                row = dict(case=name, mode=mode, layout=layout, runs=64,
                           steps=round(T / system.dt), forward_s=tf, gradient_s=tg,
                           ratio=tg / tf, compile_gradient_s=compile_g)  # fmt: skip
                print(f"{name:18s} {mode:7s} {layout:8s}: forward {tf * 1e3:7.1f} ms, gradient "
                      f"{tg * 1e3:7.1f} ms, ratio {tg / tf:5.2f}, gradient compile "
                      f"{compile_g:5.1f} s", flush=True)  # fmt: skip
                out.append(row)
    return out


def _jvps(prob, batch, runner):
    """The directional derivatives of the batch cost along each of k directions `T` (a dict
    of arrays of length k)."""

    def loss(z):
        return prob.loss(z, batch, runner)[0]

    return jax.jit(lambda z, T: jax.vmap(lambda t: jax.jvp(loss, (z,), (t,))[1])(T))


def gradient_tangents(quick):
    """The forward-mode cost of k tuned scalars (k tangents, `jax.vmap` of `jax.jvp`, as
    `jax.jacfwd` runs them) over the forward pass of the same 64-run batch, trailing layout,
    to set against the reverse-mode gradient (`gradient_ratios`; its cost does not grow with
    the number of scalars): where `mode="auto"` switches (`FORWARD_MAX_SCALARS`)."""
    out = []
    T = 5.0 if quick else 30.0
    for name, system, samples in _gradient_cases():
        prob = _problem(system, ("gamma", "mu"), T, samples, 64, jm.tuning.Cost(), "trailing",
                        mode="forward")  # fmt: skip
        batch = prob.batch(0, 64)
        z = jax.device_put(prob.z0, prob.replicated)
        tf = _time(prob.forward_loss(64), z, batch)
        jvps = _jvps(prob, batch, prob.forward_runner(64, "trailing"))
        for k in (1, 2, 4, 8) if quick else (1, 2, 4, 8, 16):
            T_k = {n: jnp.linspace(0.5, 1.5, k) for n in z}  # k directions
            tk = _time(jvps, z, T_k)
            print(f"{name:18s} forward mode, {k:2d} tangents: {tk * 1e3:7.1f} ms, "
                  f"{tk / tf:5.2f}x the forward pass ({tf * 1e3:.1f} ms)", flush=True)  # fmt: skip
            out.append(dict(case=name, tangents=k, forward_s=tf, jvp_s=tk, ratio=tk / tf))
    return out


def gradient_memory(quick):
    """XLA's temporary memory of one compiled gradient step (64 wing-rock runs) at two
    horizons: flat in forward mode, growing with the number of checkpoint blocks in reverse."""
    out = []
    system = jm.scenarios.wing_rock(mu=85.0)
    for mode in ("forward", "reverse"):
        for T in (5.0, 20.0) if quick else (15.0, 60.0):
            prob = _problem(system, ("gamma", "mu"), T, {"delta_gain": jm.montecarlo.uniform(0.8, 1.2)},
                            64, jm.tuning.Cost(), mode=mode)  # fmt: skip
            z = jax.device_put(prob.z0, prob.replicated)
            compiled = jax.jit(prob.value_and_grad).lower(z, prob.batch(0, 64)).compile()
            mib = compiled.memory_analysis().temp_size_in_bytes / 2**20
            print(f"gradient memory, {mode:7s}, {T:5.0f} s ({round(T / system.dt)} steps, block "
                  f"{prob.block}): {mib:7.2f} MiB temporary", flush=True)  # fmt: skip
            out.append(dict(mode=mode, t_final=T, block=prob.block, temp_mib=mib))
    return out


def _budget_ratio(prob, batch):
    """The measured cost of one training step in forward runs of the same batch."""
    z = jax.device_put(prob.z0, prob.replicated)
    fwd = prob.forward_loss(prob.n)
    g = jax.jit(prob.value_and_grad)
    return _time(g, z, batch) / _time(fwd, z, batch)


def _optuna(evaluator, ranges, n_trials, seed):
    """TPE on the training runs of `evaluator` (a `jm.tuning.Evaluator` with
    ``held_out=False``): the best values and every trial's cost."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)

    def objective(trial):
        values = {k: trial.suggest_float(k, lo, hi, log=lo > 0) for k, (lo, hi) in ranges.items()}
        v = evaluator.cost(values)
        return v if np.isfinite(v) else 1e30

    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=seed))
    study.optimize(objective, n_trials=n_trials)
    return dict(study.best_params), [t.value for t in study.trials]


def _row(arm, r):
    return dict(arm=arm, cost=r["cost"], stopped=r["stopped"], stopped_ci=r["stopped_ci"],
                mean_ise_bounded=r["mean_ise_bounded"], mean_tracking=r["mean_tracking"],
                control_rate_rms=r["control_rate_rms"], values=r["values"])  # fmt: skip


def wing_rock(quick, out_dir):
    """Tune gamma, sigma, mu of the wing rock (thesis gains, mu = 85) over Delta scaled +-20 %
    and the unmodeled coupling scaled +-20 %; random search and TPE at equal budget."""
    system = jm.scenarios.wing_rock(mu=85.0)
    samples = {"delta_gain": jm.montecarlo.uniform(0.8, 1.2),
               "xd_gain": jm.montecarlo.uniform(0.8, 1.2)}  # fmt: skip
    T, n, steps, n_val = (10.0, 16, 20, 64) if quick else (30.0, 64, 200, 512)
    cost = jm.tuning.Cost(tracking=1.0, rate=0.01)
    names = ("gamma", "sigma", "mu")
    t0 = time.perf_counter()
    res = jm.tuning.tune(system, names, t_final=T, samples=samples, n=n, cost=cost,
                         steps=steps, validation=n_val, progress=False)  # fmt: skip
    wall = time.perf_counter() - t0
    print(res)
    print(f"wing-rock tuning run: {steps} steps of {n} runs x {T:g} s in {wall:.1f} s "
          f"(including compilation)", flush=True)  # fmt: skip
    res.plot(out_dir / "tuning_wing_rock_curves.png")
    # equal budget: forward runs
    prob = _problem(system, names, T, samples, n, cost,
                    bounds={"gamma": (50.0, 2e4), "sigma": (1e-6, 1.0), "mu": (1.0, 87.5)})  # fmt: skip
    train = prob.batch(0, n)
    ratio = _budget_ratio(prob, train)
    budget = int(steps * n * ratio)
    print(f"one step = {ratio:.2f} forward passes of the batch: budget {budget} forward runs "
          f"({budget // n} candidates of {n} runs)", flush=True)  # fmt: skip
    ranges = {"gamma": (50.0, 2e4), "sigma": (1e-6, 1.0), "mu": (1.0, 87.5)}
    t0 = time.perf_counter()
    rs = jm.tuning.random_search(system, ranges, t_final=T, budget=budget, samples=samples, n=n,
                                 cost=cost, validation=n_val, progress=False)  # fmt: skip
    t_rs = time.perf_counter() - t0
    common = dict(t_final=T, samples=samples, cost=cost)
    t0 = time.perf_counter()
    training = jm.tuning.Evaluator(system, names, n=n, held_out=False, **common)
    best_tpe, tpe_costs = _optuna(training, ranges, budget // n, seed=0)
    t_tpe = time.perf_counter() - t0
    # tune's and random search's held-out set (seed 0, n_val runs)
    tpe = jm.tuning.Evaluator(system, names, n=n_val, **common)(best_tpe)
    rows = [_row("thesis gains (mu = 85)", res.report["initial"]),
            _row("gradient (tune)", res.report["tuned"]),
            _row("random search", rs.report["tuned"]), _row("Optuna TPE", tpe)]  # fmt: skip
    print(f"held-out, {n_val} runs (random search {t_rs:.1f} s, TPE {t_tpe:.1f} s):")
    for r in rows:
        lo, hi = r["stopped_ci"]
        print(f"  {r['arm']:24s} cost {r['cost']:.4g}  stopped {100 * r['stopped']:5.1f} % "
              f"[{100 * lo:.1f}, {100 * hi:.1f}]  mean ISE (bounded) {r['mean_ise_bounded']:.4g}"
              f"  rate RMS {r['control_rate_rms']:.4g}  {r['values']}")  # fmt: skip
    ref, tuned = rows[0], rows[1]
    ise_cut = 1 - tuned["mean_ise_bounded"] / ref["mean_ise_bounded"]
    rate_up = tuned["control_rate_rms"] / ref["control_rate_rms"] - 1
    print(f"targets: held-out mean ISE cut {100 * ise_cut:.1f} % (>= 30 % asked), stopped "
          f"{100 * ref['stopped']:.1f} % -> {100 * tuned['stopped']:.1f} % (lower asked), rate "
          f"RMS {100 * rate_up:+.1f} % (<= +20 % asked)")  # fmt: skip
    # Fig. 9's run (the thesis' uncertainty, no sampling): overshoot on the 60 deg command
    m = {"overshoot": jm.sim.metrics.Overshoot()}
    fig9 = {}
    for arm, s in (("thesis gains (mu = 85)", system), ("tuned", res.system)):
        r = jm.simulate(s, 30.0, save=False, metrics=m)
        fig9[arm] = dict(overshoot=float(r.metrics["overshoot"]), status=int(r.status),
                         ise=float(r.metrics.ise))  # fmt: skip
        print(f"Fig. 9 run, {arm}: overshoot {100 * fig9[arm]['overshoot']:.1f} % of 60 deg "
              f"(peak {60 * (1 + fig9[arm]['overshoot']):.1f} deg), ISE {fig9[arm]['ise']:.4g}, "
              f"status {jm.sim.Status(fig9[arm]['status']).name}")  # fmt: skip
    _compare_plot(rows, out_dir / "tuning_wing_rock_comparison.png")
    return dict(rows=rows, fig9=fig9, budget_forward_runs=budget, step_in_forward=ratio,
                tune_wall_s=wall, random_search_s=t_rs, tpe_s=t_tpe, tuned=res.values,
                history=res.history, tpe_costs=tpe_costs, rs_costs=rs.history["cost"],
                ise_cut=ise_cut, rate_change=rate_up, settings=res.settings)  # fmt: skip


def wing_rock_kappa(quick, out_dir):
    """The wing-rock problem of `wing_rock` with the observer speed-up kappa tuned too (a
    `jm.tuning.Design` setting L(kappa); mu kept below mu_bar(L(kappa))), against the same
    three gains without it, on the same training and held-out runs."""
    system = jm.scenarios.wing_rock(mu=85.0)
    samples = {"delta_gain": jm.montecarlo.uniform(0.8, 1.2),
               "xd_gain": jm.montecarlo.uniform(0.8, 1.2)}  # fmt: skip
    T, n, steps, n_val = (10.0, 16, 20, 64) if quick else (30.0, 64, 200, 512)
    cost = jm.tuning.Cost(tracking=1.0, rate=0.01)
    kappa = jm.scenarios.wing_rock_observer_speed(8.0)
    out = {}
    for arm, names in (("gamma, sigma, mu", ("gamma", "sigma", "mu")),
                       ("kappa, gamma, sigma, mu", (kappa, "gamma", "sigma", "mu"))):  # fmt: skip
        t0 = time.perf_counter()
        res = jm.tuning.tune(system, names, t_final=T, samples=samples, n=n, cost=cost,
                             steps=steps, validation=n_val, progress=False)  # fmt: skip
        wall = time.perf_counter() - t0
        print(f"{arm}: {wall:.1f} s")
        print(res, flush=True)
        ref, tuned = res.report["initial"], res.report["tuned"]
        out[arm] = dict(initial=_row("thesis gains (mu = 85)", ref), tuned=_row(arm, tuned),
                        ise_cut=1 - tuned["mean_ise_bounded"] / ref["mean_ise_bounded"],
                        rate_change=tuned["control_rate_rms"] / ref["control_rate_rms"] - 1,
                        L=np.asarray(res.system.observer.L).ravel().tolist(),
                        mu_bar=float(jm.tuning.mu_bar_of(res.system)), wall_s=wall,
                        stopped_at=res.settings["stopped_at"],
                        kept_step=res.settings["kept_step"],
                        fig9=_fig9_with_noise(system, res.system))  # fmt: skip
    for arm, r in out.items():
        for psd, f in r["fig9"].items():
            print(f"{arm:24s} Fig. 9 run, noise PSD {psd}: " + ", ".join(
                f"{who} overshoot {100 * x['overshoot']:.1f} %, rate RMS {x['rate_rms']:.4g}, "
                f"max |u| {x['max_abs_u']:.3g}" for who, x in f.items()))  # fmt: skip
        print(f"{arm:24s} held-out: stopped {100 * r['initial']['stopped']:.1f} % -> "
              f"{100 * r['tuned']['stopped']:.1f} %, mean ISE (bounded) cut "
              f"{100 * r['ise_cut']:.1f} %, rate RMS {100 * r['rate_change']:+.1f} %, "
              f"cost {r['initial']['cost']:.4g} -> {r['tuned']['cost']:.4g}, values "
              f"{r['tuned']['values']}, L {r['L']}, mu_bar {r['mu_bar']:.4g}")  # fmt: skip
    return out


def _with_noise(system, psd):
    """`system` with band-limited white noise of PSD `psd` (rad^2/Hz) on the roll measurement."""
    return eqx.tree_at(lambda c: c.noise, system, BandLimitedWhiteNoise(jnp.array([psd])),
                       is_leaf=lambda x: x is None)  # fmt: skip


def wing_rock_noise(quick, out_dir, psd=1e-6, weights=(1e-7, 1e-6, 1e-5, 1e-4)):
    """kappa, gamma, sigma, mu tuned with the sensor noise in the training runs (PSD `psd` on
    the roll measurement, 0.8 deg RMS at 1e-6), so that the control-rate term sees what a fast
    observer and a large mu cost; one tuning run per weight of the rate term, each reported on
    the same noisy held-out runs against the thesis gains. The issue's targets: the held-out
    mean ISE cut by >= 30 %, fewer runs stopped, the control-rate RMS up by <= 20 %."""
    system = _with_noise(jm.scenarios.wing_rock(mu=85.0), psd)
    samples = {"delta_gain": jm.montecarlo.uniform(0.8, 1.2),
               "xd_gain": jm.montecarlo.uniform(0.8, 1.2)}  # fmt: skip
    T, n, steps, n_val = (10.0, 16, 20, 64) if quick else (30.0, 64, 200, 512)
    kappa = jm.scenarios.wing_rock_observer_speed(8.0)
    rows = []
    for w in weights:
        t0 = time.perf_counter()
        res = jm.tuning.tune(system, (kappa, "gamma", "sigma", "mu"), t_final=T, samples=samples,
                             n=n, cost=jm.tuning.Cost(tracking=1.0, rate=w), steps=steps,
                             validation=n_val, progress=False)  # fmt: skip
        wall = time.perf_counter() - t0
        ref, tuned = res.report["initial"], res.report["tuned"]
        row = dict(rate_weight=w, initial=_row("thesis gains (mu = 85)", ref),
                   tuned=_row(f"rate weight {w:g}", tuned),
                   ise_cut=1 - tuned["mean_ise_bounded"] / ref["mean_ise_bounded"],
                   rate_change=tuned["control_rate_rms"] / ref["control_rate_rms"] - 1,
                   L=np.asarray(res.system.observer.L).ravel().tolist(),
                   mu_bar=float(jm.tuning.mu_bar_of(res.system)), wall_s=wall,
                   stopped_at=res.settings["stopped_at"],
                   kept_step=res.settings["kept_step"])  # fmt: skip
        rows.append(row)
        print(f"noise PSD {psd:g}, rate weight {w:g} ({wall:.1f} s): stopped "
              f"{100 * ref['stopped']:.1f} % -> {100 * tuned['stopped']:.1f} %, mean ISE "
              f"(bounded) {ref['mean_ise_bounded']:.4g} -> {tuned['mean_ise_bounded']:.4g} "
              f"({100 * row['ise_cut']:+.1f} % cut), rate RMS {ref['control_rate_rms']:.4g} -> "
              f"{tuned['control_rate_rms']:.4g} ({100 * row['rate_change']:+.1f} %), values "
              f"{row['tuned']['values']}, L {row['L']}", flush=True)  # fmt: skip
    _noise_plot(rows, out_dir / "tuning_wing_rock_noise.png")
    return dict(psd=psd, rows=rows)


def _noise_plot(rows, path):
    """The held-out trade-off of the noisy tuning runs (one point per rate weight) against the
    issue's targets (the caption is in docs/tuning.md)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.6, 3.4), layout="constrained")
    ax.axvspan(-100, 20, color="0.92", label="rate RMS within +20 %")
    ax.axhline(30, color="0.5", ls="--", lw=0.8, label="ISE cut 30 %")
    ref = rows[0]["initial"]["stopped"] if rows else float("nan")
    ax.plot([0], [0], "ks", label=f"thesis gains (κ = 8, μ = 85), stopped {100 * ref:.0f} %")
    for r in rows:
        ax.plot(100 * r["rate_change"], 100 * r["ise_cut"], "o", color="C0")
        ax.annotate(f"w = {r['rate_weight']:g}, κ = {r['tuned']['values']['kappa']:.3g}\n"
                    f"stopped {100 * r['tuned']['stopped']:.0f} %",
                    (100 * r["rate_change"], 100 * r["ise_cut"]), fontsize=7,
                    xytext=(4, 4), textcoords="offset points")  # fmt: skip
    xs = [100 * r["rate_change"] for r in rows] + [0.0, 30.0]
    ys = [100 * r["ise_cut"] for r in rows] + [0.0, 30.0]
    ax.set_xlim(min(xs) - 10, max(xs) + 0.35 * (max(xs) - min(xs)) + 10)
    ax.set_ylim(min(ys) - 5, max(ys) + 10)
    ax.set_xlabel("control-rate RMS change, held out (%)")
    ax.set_ylabel("mean ISE cut, bounded runs (%)")
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=150)
    plt.close(fig)


def _fig9_with_noise(system, tuned, psds=(0.0, 1e-6)):
    """Fig. 9's run (the thesis' uncertainty, 30 s) of the thesis gains and the tuned ones,
    without and with band-limited white noise on the roll measurement (PSD in rad^2/Hz;
    1e-6 is an RMS of 0.8 deg at dt = 0.005 s), which no cost of the tuning run contains."""
    m = {"overshoot": jm.sim.metrics.Overshoot()}
    out = {}
    for psd in psds:
        out[psd] = {}
        for who, s in (("thesis", system), ("tuned", tuned)):
            if psd:
                s = _with_noise(s, psd)
            r = jm.simulate(s, 30.0, save=False, metrics=m, key=jax.random.key(0) if psd else None)
            out[psd][who] = dict(overshoot=float(r.metrics["overshoot"]),
                                 rate_rms=float(r.metrics.control_rate_rms),
                                 max_abs_u=float(r.metrics.max_abs_u), status=int(r.status))  # fmt: skip
    return out


def _compare_plot(rows, path):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9.0, 2.8), layout="constrained")
    names = [r["arm"].replace(" (", "\n(") for r in rows]
    for ax, key, label in zip(axes, ("mean_ise_bounded", "stopped", "control_rate_rms"),
                              ("mean ISE, bounded runs (rad² s)", "runs stopped (fraction)",
                               "control-rate RMS (rad/s)")):  # fmt: skip
        ax.bar(range(len(rows)), [r[key] for r in rows], color="0.6")
        ax.set_xticks(range(len(rows)), names, fontsize=7)
        ax.set_ylabel(label)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def spacecraft(quick, out_dir):
    """Chapter 3 spacecraft with noise: tune tau and gamma on a cost trading tracking against
    the high-pass noise in u_ad; the trade-off over the weight, and the thesis' tau = 0.5."""
    system = jm.scenarios.spacecraft(chapter=3)
    samples = {"Lambda": jm.montecarlo.uniform(0.8, 1.2)}
    T, n, steps, n_val = (20.0, 4, 5, 8) if quick else (150.0, 8, 30, 32)
    # tracking ~2e-3 against ~90 N² m² of high-pass u_ad at the thesis gains: w ~ 1e-5 balances
    weights = (0.0, 1e-5) if quick else (0.0, 1e-6, 1e-5, 1e-4, 1e-3)
    points = []
    for w in weights:
        cost = jm.tuning.Cost(tracking=1.0, noise=w, noise_signal="u_ad", noise_cutoff_hz=1.0)
        t0 = time.perf_counter()
        res = jm.tuning.tune(system, ("tau", "gamma"), t_final=T, samples=samples, n=n,
                             cost=cost, steps=steps, validation=n_val, progress=False,
                             optimizer=__import__("optax").adam(0.1))  # fmt: skip
        wall = time.perf_counter() - t0
        for arm in ("initial", "tuned"):
            r = res.report[arm]
            points.append(dict(weight=w, arm=arm, tau=r["values"]["tau"],
                               gamma=r["values"]["gamma"], tracking=r["terms"]["tracking"],
                               noise=r["terms"].get("noise", float("nan")),
                               stopped=r["stopped"], wall_s=wall))  # fmt: skip
        print(f"weight {w:g}: tau {res.initial['tau']:.3g} -> {float(res.values['tau']):.3g}, "
              f"gamma {res.initial['gamma']:.4g} -> {float(res.values['gamma']):.4g} "
              f"({wall:.0f} s)", flush=True)  # fmt: skip
    # the noise term of every point (the w = 0 runs did not stream it): evaluate on one cost
    full = jm.tuning.Cost(tracking=1.0, noise=1.0, noise_signal="u_ad", noise_cutoff_hz=1.0)
    held_out = jm.tuning.Evaluator(system, ("tau", "gamma"), t_final=T, samples=samples,
                                   n=n_val, cost=full)  # fmt: skip
    curve = []
    for p in points:
        r = held_out({k: p[k] for k in ("tau", "gamma")})
        curve.append(dict(p, tracking=r["terms"]["tracking"], noise=r["terms"]["noise"]))
        print(f"  w {p['weight']:7g} {p['arm']:7s} tau {p['tau']:.3g} gamma {p['gamma']:.4g}: "
              f"tracking {r['terms']['tracking']:.4g}, high-pass power of u_ad "
              f"{r['terms']['noise']:.4g}, stopped {100 * r['stopped']:.0f} %")  # fmt: skip
    _tradeoff_plot(curve, out_dir / "tuning_spacecraft_tradeoff.png")
    return dict(curve=curve, horizon_s=T, n_train=n, steps=steps, n_validation=n_val)


def _tradeoff_plot(curve, path):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 3.4), layout="constrained")
    tuned = [c for c in curve if c["arm"] == "tuned"]
    thesis = [c for c in curve if c["arm"] == "initial"][0]
    ax.plot([c["noise"] for c in tuned], [c["tracking"] for c in tuned], "o-", label="tuned τ, γ")
    for c in tuned:
        ax.annotate(f"w={c['weight']:g}", (c["noise"], c["tracking"]), fontsize=7,
                    textcoords="offset points", xytext=(4, 4))  # fmt: skip
    ax.plot([thesis["noise"]], [thesis["tracking"]], "s", color="k", label="thesis τ = 0.5")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("high-pass power of $u_{ad}$ above 1 Hz (N² m²)")
    ax.set_ylabel("tracking cost, mean square error of q (–)")
    ax.legend(frameon=False)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--part", default="all",
                    choices=("all", "gradient", "wing-rock", "wing-rock-kappa", "wing-rock-noise",
                             "spacecraft"))  # fmt: skip
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="benchmarks/results", help="folder for the JSON and figures")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"devices": [str(d) for d in jax.devices()], "quick": args.quick}
    if args.part in ("all", "gradient"):
        result["gradient"] = gradient_ratios(args.quick)
        result["gradient_tangents"] = gradient_tangents(args.quick)
        result["gradient_memory"] = gradient_memory(args.quick)
    if args.part in ("all", "wing-rock"):
        result["wing_rock"] = wing_rock(args.quick, out)
    if args.part in ("all", "wing-rock-kappa"):
        result["wing_rock_kappa"] = wing_rock_kappa(args.quick, out)
    if args.part in ("all", "wing-rock-noise"):
        result["wing_rock_noise"] = wing_rock_noise(args.quick, out)
    if args.part in ("all", "spacecraft"):
        result["spacecraft"] = spacecraft(args.quick, out)
    path = out / f"tuning_{args.part}{'_quick' if args.quick else ''}.json"
    path.write_text(json.dumps(plain(result), indent=1, allow_nan=False))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
