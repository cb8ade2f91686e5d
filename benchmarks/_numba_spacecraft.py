r"""A Numba baseline of the Chapter 4 flexible-spacecraft closed loop, noise off.

The loop of `jaxmrac.scenarios.spacecraft(4)` (thesis §4.4, Figs. 21–23) written out by hand as
one `numba.njit(parallel=True)` kernel, one run per `prange` iteration (`_one_run`, scalar
loops over the run's own small arrays, nothing allocated per step), float64, fastmath off.
The order of a step is that of `jaxmrac.sim._kernel._advance` (docs/architecture.md):

1. $y_k = q$ (the quaternion vector part of the plant state $s_k$), $r_k = r_0$ (a step);
2. $u_{n,k} = K_r r - K_x\hat x_k$ (2.11);
3. the delay line: the record $\phi(a\odot(y_k, u_{k-1})/s)$ (the activations are cached: one
   potential per signal), $\xi_k$ read from the ring of the last records *before* the new one
   is written, $\zeta_1 = [1, \xi_k]$ (49 functions for 11 taps of $y$ and 5 of $u$);
4. $\zeta_2 = \phi(25\,K_x\hat x/150)$, $\zeta_3 = K_r r$; $u_{ad} = \sum_b\hat W_b^T\zeta_b$,
   $\tilde y = M(y - C\hat x)$, the weights advanced by the exact ("zoh") rule of
   `jaxmrac.control.laws` with the divisors $c_\mu$ of each channel; $u = u_n - u_{ad}$
   (what depends on the step command only, $u_r$, the $\hat D$ law's decay and gain and the
   reference model's input, is computed once per run);
5. the plant (13 states, (2.74)–(2.76), pseudo-control inversion
   $\tau = J\bar Q^{-1}\Lambda u$) by one RK4 step with $u$ held;
6. the forward-Euler observer (2.12) driven by $u_n$, the reference model (2.13) discretised
   exactly (expm, precomputed here with SciPy);
7. the ISE of $y_r - y_m$ at $t_k$ (rectangle rule), then the divergence check: a run whose
   tracking error exceeds `error_bound`, whose new state leaves `divergence_bound` or whose
   estimate or control is not finite stops there, keeping its last good state and ISE (what
   jaxmrac's freeze keeps). Not checked: jaxmrac's bound on the new weights (which a bounded
   run never approaches); a run that stops has no history after it.

Every number is read off the jaxmrac `ClosedLoop` (`kernel_args`); the kernel does not import
jaxmrac. `check_supported` refuses a system with another structure (noise, filtered error,
another rule, ...), so that the baseline cannot silently compute another loop.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import scipy.linalg

_M = 3  # outputs (the attitude q) and inputs (the pseudo-control u1)
_NX = 6  # the design model's state


def check_supported(system):
    """Raise ValueError unless `system` has the structure the kernel implements."""
    a = system.adaptive
    problems = []

    def need(cond, what):
        if not cond:
            problems.append(what)

    need(system.noise is None, "no sensor noise")
    need(system.integrator == "rk4" and system.n_substeps == 1, "RK4 with one substep")
    need(system.observer.rule == "euler" and system.observer.Br is None, "Euler observer, no Br")
    need(type(system.reference).__name__ == "Step", "a Step command")
    need(type(system.nominal).__name__ == "NominalController", "the controller (2.11)")
    need(np.shape(system.observer.A) == (_NX, _NX), f"a design model of {_NX} states")
    p = system.plant
    need(p.control == "pseudo" and p.inversion == "exact" and not p.linear, "Ch. 4 plant")
    need(p.n_y == _M and p.n_u == _M, f"{_M} outputs and inputs")
    need(a is not None and a.adapt and a.weight_rule == "zoh", "an adapting element, zoh rule")
    if a is not None:
        need(type(a.error).__name__ == "OutputError", "the unfiltered output error (2.17)")
        need(a.cached_channel == 0 and len(a.channels) == 3, "channels W1 (cached), W2, D")
        if len(a.channels) == 3:
            c1, c2, c3 = a.channels
            need(c1.basis.kind == "sigmoid" and c1.basis.bias, "W1: sigmoids with bias")
            need(c2.source == "u_x" and c2.basis.kind == "sigmoid" and not c2.basis.bias, "W2")
            need(c3.source == "u_r" and c3.diagonal and c3.basis.kind == "linear", "D")
            need(not c3.basis.bias and not c2.diagonal and not c1.diagonal, "bias/diagonal")
    if problems:
        raise ValueError("unsupported system; the kernel needs: " + ", ".join(problems))


def kernel_args(system):
    """The constants of the kernel, as NumPy float64 arrays, read off `system`."""
    check_supported(system)
    f = lambda x: np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    p, ob, nom, a = system.plant, system.observer, system.nominal, system.adaptive
    dt = float(system.dt)
    A, B, C, L = f(ob.A), f(ob.B), f(ob.C), f(ob.L)
    Kx, Kr = f(nom.Kx), f(nom.Kr)
    n = A.shape[0]
    # observer, forward Euler (`Observer.discretise`, rule "euler")
    Phi_o = np.eye(n) + dt * (A - L @ C)
    Gu_o, Gy_o = dt * B, dt * L
    # reference model (2.13): A_m = A - B Kx, B_m = B Kr, exact with r held
    Am, Bm = A - B @ Kx, B @ Kr
    q = Bm.shape[1]
    Mz = np.zeros((n + q, n + q))
    Mz[:n, :n], Mz[:n, n:] = Am, Bm
    E = scipy.linalg.expm(Mz * dt)[:n]
    J, delta = f(p.J), f(p.delta)
    freqs, damp = f(p.mode_frequencies), f(p.mode_damping)
    dl = a.delay_line
    c1, c2, c3 = a.channels
    divs = [float(a.mu_divisor if c.mu_divisor is None else c.mu_divisor) for c in a.channels]
    return dict(
        dt=dt,
        x0=f(system.x0),
        xhat0=f(system.xhat0),
        J=J,
        delta=delta,
        Cd=2.0 * damp * freqs,
        Kd=freqs**2,
        Jmb_inv=np.linalg.inv(J - delta.T @ delta),
        Kx=Kx,
        Kr=Kr,
        r0=f(system.reference.r0),
        C=C,
        Phi_o=Phi_o,
        Gu_o=Gu_o,
        Gy_o=Gy_o,
        Cm=f(system.Cr),
        Phi_m=f(E[:, :n]),
        Gam_m=f(E[:, n:]),
        M=f(a.error.M),
        pot1=f(c1.basis.potentials),
        scale1=f(c1.basis.scale),
        pot2=f(c2.basis.potentials),
        scale2=f(c2.basis.scale),
        pot3=f(c3.basis.potentials),
        scale3=f(c3.basis.scale),
        gammas=f([float(c.gamma) for c in a.channels]),
        sigmas=f([float(c.sigma) for c in a.channels]),
        divs=f(divs),
        mu=float(a.mu),
        n_y_taps=int(dl.n_y_taps),
        n_u_taps=int(dl.n_u_taps),
        delay=int(dl.delay_samples),
        divergence_bound=float(system.divergence_bound),
        error_bound=float(system.error_bound),
    )


def simulate_numba(system, t_final, Lambdas, *, history=True):
    r"""Simulate `len(Lambdas)` runs of `system`, run i with the input uncertainty `Lambdas[i]`.

    Arguments:
        system: the jaxmrac `ClosedLoop` of `jaxmrac.scenarios.spacecraft(4)` (noise off).
        t_final: horizon (s), a whole number of samples.
        Lambdas: shape `(N, 3)`, $\lambda_i$ of (4.55) per run (the system's own Λ is not
            used).
        history: record $y_k$ of run 0 (`res.y` of `jaxmrac.simulate`).

    Returns:
        dict with ``y0`` (`(n_steps, 3)`, run 0's $y_k$, NaN after a stop; `(0, 3)` without
        `history`), ``final_state`` (`(N, 13)`, the plant state at the end or at the stop),
        ``ise`` (`(N,)`) and ``diverged`` (`(N,)` bool).
    """
    k = kernel_args(system)
    n_steps = round(t_final / k["dt"])
    if abs(n_steps * k["dt"] - t_final) > 1e-9 * max(1.0, t_final):
        raise ValueError(f"t_final={t_final} is not a whole number of samples dt={k['dt']}")
    lam = np.ascontiguousarray(np.asarray(Lambdas, dtype=np.float64))
    if lam.ndim != 2 or lam.shape[1] != 3:
        raise ValueError(f"Lambdas must have shape (N, 3), got {lam.shape}")
    y0 = np.full((n_steps if history else 0, 3), np.nan)
    final, ise, div = _kernel(n_steps, lam, y0, *(k[n] for n in _ARGS))
    return dict(y0=y0, final_state=final, ise=ise, diverged=div)


_ARGS = (
    "dt", "x0", "xhat0", "J", "delta", "Cd", "Kd", "Jmb_inv", "Kx", "Kr", "r0", "C", "Phi_o",
    "Gu_o", "Gy_o", "Cm", "Phi_m", "Gam_m", "M", "pot1", "scale1", "pot2", "scale2", "pot3",
    "scale3", "gammas", "sigmas", "divs", "mu", "n_y_taps", "n_u_taps", "delay",
    "divergence_bound", "error_bound",
)  # fmt: skip


@numba.njit(fastmath=False, inline="always")
def _phi1(z):
    r"""$\varphi(z) = (1 - e^{-z})/z$ as `jaxmrac.control.laws._phi1` evaluates it."""
    if abs(z) < 1e-6:
        return 1.0 - 0.5 * z + z**2 / 6.0
    return -math.expm1(-z) / z


@numba.njit(fastmath=False, inline="always")
def _vector_field(s, u, lam, J, delta, Cd, Kd, Jmb_inv, out, tmp):
    """$\\dot s$ of `Spacecraft.vector_field` (pseudo-control, exact inversion) into `out`;
    `tmp` is scratch of at least N (the modes)."""
    nm = delta.shape[0]
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    w0, w1, w2 = s[4], s[5], s[6]
    # torque: tau = J Qbar^-1 (Lambda u)
    v0, v1, v2 = lam[0] * u[0], lam[1] * u[1], lam[2] * u[2]
    cx0 = q2 * v2 - q3 * v1
    cx1 = q3 * v0 - q1 * v2
    cx2 = q1 * v1 - q2 * v0
    qv = q1 * v0 + q2 * v1 + q3 * v2
    n0 = q0**2 * v0 - q0 * cx0 + q1 * qv
    n1 = q0**2 * v1 - q0 * cx1 + q2 * qv
    n2 = q0**2 * v2 - q0 * cx2 + q3 * qv
    den = q0 * (q0**2 + (q1 * q1 + q2 * q2 + q3 * q3))
    tiny = 1.4901161193847656e-08  # sqrt(eps) of float64
    if not abs(den) > tiny:
        den = -tiny if den < 0 else tiny
    i0, i1, i2 = n0 / den, n1 / den, n2 / den
    t0 = J[0, 0] * i0 + J[0, 1] * i1 + J[0, 2] * i2
    t1 = J[1, 0] * i0 + J[1, 1] * i1 + J[1, 2] * i2
    t2 = J[2, 0] * i0 + J[2, 1] * i1 + J[2, 2] * i2
    # modal = C eta' + K eta; rhs = tau + delta^T modal; h = J w + delta^T eta'
    r0, r1, r2 = t0, t1, t2
    h0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    h1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    h2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    for j in range(nm):
        eta, deta = s[7 + j], s[7 + nm + j]
        m = Cd[j] * deta + Kd[j] * eta
        tmp[j] = m
        r0 += delta[j, 0] * m
        r1 += delta[j, 1] * m
        r2 += delta[j, 2] * m
        h0 += delta[j, 0] * deta
        h1 += delta[j, 1] * deta
        h2 += delta[j, 2] * deta
    r0 -= w1 * h2 - w2 * h1
    r1 -= w2 * h0 - w0 * h2
    r2 -= w0 * h1 - w1 * h0
    out[0] = -0.5 * (q1 * w0 + q2 * w1 + q3 * w2)
    out[1] = 0.5 * ((q2 * w2 - q3 * w1) + q0 * w0)
    out[2] = 0.5 * ((q3 * w0 - q1 * w2) + q0 * w1)
    out[3] = 0.5 * ((q1 * w1 - q2 * w0) + q0 * w2)
    d0 = Jmb_inv[0, 0] * r0 + Jmb_inv[0, 1] * r1 + Jmb_inv[0, 2] * r2
    d1 = Jmb_inv[1, 0] * r0 + Jmb_inv[1, 1] * r1 + Jmb_inv[1, 2] * r2
    d2 = Jmb_inv[2, 0] * r0 + Jmb_inv[2, 1] * r1 + Jmb_inv[2, 2] * r2
    out[4], out[5], out[6] = d0, d1, d2
    for j in range(nm):
        out[7 + j] = s[7 + nm + j]
        out[7 + nm + j] = -tmp[j] - (delta[j, 0] * d0 + delta[j, 1] * d1 + delta[j, 2] * d2)


@numba.njit(parallel=True, fastmath=False)
def _kernel(
    n_steps, Lambdas, y_hist, dt, x0, xhat0, J, delta, Cd, Kd, Jmb_inv, Kx, Kr, r0, C, Phi_o,
    Gu_o, Gy_o, Cm, Phi_m, Gam_m, M, pot1, scale1, pot2, scale2, pot3, scale3, gammas, sigmas,
    divs, mu, n_y_taps, n_u_taps, delay, divergence_bound, error_bound,
):  # fmt: skip
    N = Lambdas.shape[0]
    final = np.empty((N, x0.shape[0]))
    ise_out = np.empty(N)
    div_out = np.zeros(N, dtype=np.bool_)
    for i in numba.prange(N):
        n_hist = y_hist.shape[0] if i == 0 else 0  # (run 0 only)
        s, ise, diverged = _one_run(
            n_steps, Lambdas[i], y_hist[:n_hist], dt, x0, xhat0, J,
            delta, Cd, Kd, Jmb_inv, Kx, Kr, r0, C, Phi_o, Gu_o, Gy_o, Cm, Phi_m, Gam_m, M, pot1,
            scale1, pot2, scale2, pot3, scale3, gammas, sigmas, divs, mu, n_y_taps, n_u_taps,
            delay, divergence_bound, error_bound,
        )  # fmt: skip
        final[i] = s
        ise_out[i] = ise
        div_out[i] = diverged
    return final, ise_out, div_out


@numba.njit(fastmath=False)
def _one_run(
    n_steps, lam, y_hist, dt, x0, xhat0, J, delta, Cd, Kd, Jmb_inv, Kx, Kr, r0, C, Phi_o,
    Gu_o, Gy_o, Cm, Phi_m, Gam_m, M, pot1, scale1, pot2, scale2, pot3, scale3, gammas, sigmas,
    divs, mu, n_y_taps, n_u_taps, delay, divergence_bound, error_bound,
):  # fmt: skip
    """One run: `(final state, ISE, diverged)`; y_k into `y_hist` unless it is empty."""
    ns = x0.shape[0]
    nx, m, p = _NX, _M, _M  # compile-time constants (checked by `check_supported`)
    nm = delta.shape[0]
    n_sig = p + m  # a record (y_k, u_{k-1})
    n_taps = max(n_y_taps, n_u_taps, 1)
    n_buf = (n_taps - 1) * delay + 1
    nb1 = 1 + p * n_y_taps + m * n_u_taps  # W1's basis functions (bias + taps)
    save = y_hist.shape[0] > 0
    # the channels' law constants: a = gamma sigma, b = gamma / (c_mu mu), exp(-a dt)
    ga = np.empty(3)
    gb = np.empty(3)
    for c in range(3):
        ga[c] = gammas[c] * sigmas[c]
        gb[c] = gammas[c] * (1.0 / (divs[c] * mu))
    decay1 = math.exp(-ga[0] * dt)
    decay2 = math.exp(-ga[1] * dt)
    h2 = 0.5 * dt
    # The command is a step: u_r = Kr r, zeta_3 = u_r, the D law's decay and gain, and the
    # reference model's Gam_m r are the same at every sample, so they are computed once (the
    # same operations as in the loop would be).
    ur = np.zeros(m)
    z3 = np.empty(m)
    decay3 = np.empty(m)
    gain3 = np.empty(m)
    for j in range(m):
        for t in range(r0.shape[0]):
            ur[j] += Kr[j, t] * r0[t]
        z3[j] = pot3[j] * (ur[j] / scale3[j])
        lm = ga[2] + gb[2] * z3[j] ** 2
        decay3[j] = math.exp(-lm * dt)
        gain3[j] = gammas[2] * dt * _phi1(lm * dt) * z3[j]
    gam_r = np.zeros(Gam_m.shape[0])
    for j in range(Gam_m.shape[0]):
        for t in range(r0.shape[0]):
            gam_r[j] += Gam_m[j, t] * r0[t]
    s = x0.copy()
    xhat = xhat0.copy()
    xm = np.zeros(Phi_m.shape[0])
    W1 = np.zeros((nb1, m))
    W2 = np.zeros((m, m))
    d3 = np.zeros(m)
    u_prev = np.zeros(m)
    buf = np.empty((n_buf, n_sig))
    rec = np.empty(n_sig)
    z1 = np.empty(nb1)
    z2 = np.empty(m)
    un = np.empty(m)
    u = np.empty(m)
    y = np.empty(p)
    ym = np.empty(p)
    e = np.empty(m)
    v = np.empty(m)
    v2a = np.empty(m)
    dy = np.empty(p)
    col = np.empty(m)
    xnew = np.empty(nx)
    xmnew = np.empty(xm.shape[0])
    k1 = np.empty(ns)
    k2 = np.empty(ns)
    k3 = np.empty(ns)
    k4 = np.empty(ns)
    st = np.empty(ns)
    tmp = np.empty(nm)
    # the buffer holds the activated initial record (y_0, u_{-1} = 0) in every slot
    for j in range(n_sig):
        val = s[1 + j] if j < p else 0.0
        rec[j] = math.tanh(0.5 * (pot1[j] * (val / scale1[j])))
    for t in range(n_buf):
        for j in range(n_sig):
            buf[t, j] = rec[j]
    ise = 0.0
    diverged = False
    head = 0
    for k in range(n_steps):
        # 1. measurement
        for j in range(p):
            y[j] = s[1 + j]
        # 2. nominal control u_n = Kr r - Kx xhat; u_x = Kx xhat, u_r = Kr r
        for j in range(m):
            ux = 0.0
            for t in range(nx):
                ux += Kx[j, t] * xhat[t]
            un[j] = ur[j] - ux
            z2[j] = math.tanh(0.5 * (pot2[j] * (ux / scale2[j])))
        # 3. the delay line: the new activated record, then xi_k read before the write
        for j in range(n_sig):
            val = y[j] if j < p else u_prev[j - p]
            rec[j] = math.tanh(0.5 * (pot1[j] * (val / scale1[j])))
        # (tap t lies t D samples back, in slot (k - t D) mod n_buf; `head` = k mod n_buf)
        z1[0] = 1.0
        off = 1 + p * n_y_taps
        for j in range(p):
            z1[1 + j] = rec[j]
        for j in range(m):
            z1[off + j] = rec[p + j]
        for t in range(1, n_taps):
            slot = head - t * delay
            if slot < 0:
                slot += n_buf
            if t < n_y_taps:
                for j in range(p):
                    z1[1 + t * p + j] = buf[slot, j]
            if t < n_u_taps:
                for j in range(m):
                    z1[off + t * m + j] = buf[slot, p + j]
        # 4. the error and u_ad = W1^T z1 + W2^T z2 + D z3
        for t in range(p):
            acc = 0.0
            for j in range(nx):
                acc += C[t, j] * xhat[j]
            dy[t] = y[t] - acc
        for j in range(m):
            acc = 0.0
            for t in range(p):
                acc += M[j, t] * dy[t]
            e[j] = acc
        # v = W1^T z1 and |z1|^2 in one pass, in scalars (m = 3: the accumulators stay in
        # registers; array accumulators would go through memory, as they may alias W1)
        ss = 0.0
        v0 = v1 = v2 = 0.0
        for t in range(nb1):
            zt = z1[t]
            ss += zt * zt
            v0 += zt * W1[t, 0]
            v1 += zt * W1[t, 1]
            v2 += zt * W1[t, 2]
        v[0], v[1], v[2] = v0, v1, v2
        for j in range(m):
            v2a[j] = 0.0
        for t in range(m):
            for j in range(m):
                v2a[j] += z2[t] * W2[t, j]
        for j in range(m):
            u[j] = un[j] - ((v[j] + v2a[j]) + z3[j] * d3[j])
        # the weights, zoh rule: W1 (full), W2 (full), D (diagonal)
        shrink = decay1 * gb[0] * dt * _phi1(gb[0] * ss * dt)
        gain = gammas[0] * dt * _phi1((ga[0] + gb[0] * ss) * dt)
        c0 = gain * e[0] - shrink * v0
        c1 = gain * e[1] - shrink * v1
        c2 = gain * e[2] - shrink * v2
        for t in range(nb1):
            zt = z1[t]
            W1[t, 0] = decay1 * W1[t, 0] + zt * c0
            W1[t, 1] = decay1 * W1[t, 1] + zt * c1
            W1[t, 2] = decay1 * W1[t, 2] + zt * c2
        ss = 0.0
        for t in range(m):
            ss += z2[t] * z2[t]
        shrink = decay2 * gb[1] * dt * _phi1(gb[1] * ss * dt)
        gain = gammas[1] * dt * _phi1((ga[1] + gb[1] * ss) * dt)
        for j in range(m):
            col[j] = gain * e[j] - shrink * v2a[j]
        for t in range(m):
            for j in range(m):
                W2[t, j] = decay2 * W2[t, j] + z2[t] * col[j]
        for j in range(m):
            d3[j] = decay3[j] * d3[j] + gain3[j] * e[j]
        # 5. the plant, RK4 with u held
        _vector_field(s, u, lam, J, delta, Cd, Kd, Jmb_inv, k1, tmp)
        for j in range(ns):
            st[j] = s[j] + h2 * k1[j]
        _vector_field(st, u, lam, J, delta, Cd, Kd, Jmb_inv, k2, tmp)
        for j in range(ns):
            st[j] = s[j] + h2 * k2[j]
        _vector_field(st, u, lam, J, delta, Cd, Kd, Jmb_inv, k3, tmp)
        for j in range(ns):
            st[j] = s[j] + dt * k3[j]
        _vector_field(st, u, lam, J, delta, Cd, Kd, Jmb_inv, k4, tmp)
        # 6. observer (driven by u_n) and reference model
        for j in range(nx):
            acc = 0.0
            for t in range(nx):
                acc += Phi_o[j, t] * xhat[t]
            for t in range(m):
                acc += Gu_o[j, t] * un[t]
            for t in range(p):
                acc += Gy_o[j, t] * y[t]
            xnew[j] = acc
        for j in range(p):
            acc = 0.0
            for t in range(xm.shape[0]):
                acc += Cm[j, t] * xm[t]
            ym[j] = acc
        for j in range(xm.shape[0]):
            acc = 0.0
            for t in range(xm.shape[0]):
                acc += Phi_m[j, t] * xm[t]
            xmnew[j] = acc + gam_r[j]
        # 7. the metric of sample k and the divergence check
        if save:
            for j in range(p):
                y_hist[k, j] = y[j]
        err2 = 0.0
        ok = True
        for j in range(p):
            ej = s[1 + j] - ym[j]
            err2 += ej * ej
            ok = ok and not abs(ej) > error_bound  # (a NaN is caught below)
        for j in range(ns):
            sj = s[j] + (dt / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            st[j] = sj
            ok = ok and abs(sj) < divergence_bound  # (False for a NaN too)
        fin = 0.0
        for j in range(nx):
            fin += xnew[j]
        for j in range(m):
            fin += u[j]
        if not (ok and math.isfinite(fin)):
            diverged = True
            break
        ise += dt * err2
        for j in range(n_sig):
            buf[head, j] = rec[j]
        head = head + 1 if head + 1 < n_buf else 0
        for j in range(ns):
            s[j] = st[j]
        for j in range(nx):
            xhat[j] = xnew[j]
        for j in range(xm.shape[0]):
            xm[j] = xmnew[j]
        for j in range(m):
            u_prev[j] = u[j]
    return s, ise, diverged
