"""Plain-loop baselines of the wing-rock closed loop (thesis §2.4), independent of jaxmrac.

The same sampled-data semantics as `jaxmrac.simulate` (docs/architecture.md), written out by hand:
delay-line adaptive law (2.23) with the basis (2.72), forward-Euler observer and weights, RK4
plant with `u` held. Used (1) by `tests/test_sim_reference_loop.py` as an independent reference for
the trajectory and (2) by `benchmarks/bench_wing_rock.py` as the NumPy and Numba speed baselines.

All gains are taken as arguments so the loops do not import jaxmrac.
"""

from __future__ import annotations

import numpy as np

B = np.array([0.0, -0.2789, 0.2274, -0.9368, 0.1432, 0.3218])
F = np.array([[0.0, 1.0], [-0.0004, -0.0320]])


def _f(s, u, b):
    """Wing rock + unmodeled dynamics (2.67)–(2.71); s: (N, 4), u: (N,), b: (N, 6)."""
    phi, p, xd1, xd2 = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
    delta = (
        b[:, 0]
        + b[:, 1] * phi
        + b[:, 2] * p
        + b[:, 3] * np.abs(phi) * p
        + b[:, 4] * np.abs(p) * p
        + b[:, 5] * phi**3
    )
    return np.stack([p, delta + u + xd2, xd2, F[1, 0] * xd1 + F[1, 1] * xd2 + p], axis=1)


def loop_args(system, gamma=None, sigma=None, mu=None, b=None, n=1):
    """Keyword arguments of `numpy_wing_rock` read off a jaxmrac wing-rock `ClosedLoop`.

    Only attributes are read (as NumPy arrays), so the loops stay independent of jaxmrac's
    code. `gamma`, `sigma`, `mu` (shape (N,)) and `b` (shape (N, 6)) override the system's
    values per run; otherwise the system's values are repeated `n` times. The loops here
    assume the defaults of `jaxmrac.scenarios.wing_rock` for everything else (d0 = 1, F, G,
    M = 1, forward-Euler observer, one RK4 substep, a step command).
    """
    import scipy.linalg

    ch = system.adaptive.channels[0]
    dl = system.adaptive.delay_line
    A, B_ = np.asarray(system.observer.A), np.asarray(system.observer.B)
    Kx, Kr = np.asarray(system.nominal.Kx), np.asarray(system.nominal.Kr)
    # reference model (2.13), exact discretisation with r held
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = A - B_ @ Kx, B_ @ Kr
    E = scipy.linalg.expm(M * system.dt)

    def per_run(value, default, shape):
        if value is None:
            return np.broadcast_to(np.asarray(default, dtype=float), shape).copy()
        return np.asarray(value, dtype=float)

    if gamma is not None:
        n = np.shape(gamma)[0]
    elif b is not None:
        n = np.shape(b)[0]
    return dict(
        Kx=Kx[0],
        Kr=float(Kr[0, 0]),
        L=np.asarray(system.observer.L)[:, 0],
        Phi_m=E[:2, :2],
        Gam_m=E[:2, 2],
        r0=float(np.asarray(system.reference.r0)[0]),
        gamma=per_run(gamma, ch.gamma, (n,)),
        sigma=per_run(sigma, ch.sigma, (n,)),
        mu=per_run(mu, system.adaptive.mu, (n,)),
        b=per_run(b, system.plant.b, (n, 6)),
        a=_per_regressor(ch.basis.potentials, dl),
        scale=_per_regressor(ch.basis.scale, dl),
        D=dl.delay_samples,
        dt=system.dt,
        n_y_taps=dl.n_y_taps,
        n_u_taps=dl.n_u_taps,
    )


def numpy_wing_rock(
    n_steps,
    *,
    Kx,
    Kr,
    L,
    Phi_m,
    Gam_m,
    r0,
    gamma,
    sigma,
    mu,
    b,
    a,
    scale,
    D,
    dt=0.005,
    n_y_taps=4,
    n_u_taps=2,
):
    """Vectorised over a batch: gamma, sigma, mu of shape (N,), b of shape (N, 6).

    Returns (phi history (n_steps, N), u history (n_steps, N), final weights (N, 7)).
    """
    N = gamma.shape[0]
    n_buf = (max(n_y_taps, n_u_taps) - 1) * D + 1
    s = np.zeros((N, 4))
    xh = np.zeros((N, 2))
    xm = np.zeros(2)
    W = np.zeros((N, 1 + n_y_taps + n_u_taps))
    buf = np.zeros((n_buf, N, 2))  # records (y_k, u_{k-1}), time-major
    u_prev = np.zeros(N)
    phis, us = np.empty((n_steps, N)), np.empty((n_steps, N))
    lags = np.arange(max(n_y_taps, n_u_taps)) * D
    for k in range(n_steps):
        y = s[:, 0]
        buf[k % n_buf, :, 0] = y
        buf[k % n_buf, :, 1] = u_prev
        rec = buf[(k - lags) % n_buf]  # (taps, N, 2)
        xi = np.concatenate([rec[:n_y_taps, :, 0], rec[:n_u_taps, :, 1]], axis=0).T
        zeta = np.concatenate([np.ones((N, 1)), np.tanh(0.5 * a * xi / scale)], axis=1)
        u_ad = np.sum(W * zeta, axis=1)
        u_n = -(Kx[0] * xh[:, 0] + Kx[1] * xh[:, 1]) + Kr * r0
        u = u_n - u_ad
        e = y - xh[:, 0]
        W = W + dt * gamma[:, None] * (zeta * (e - u_ad / (2.0 * mu))[:, None] - sigma[:, None] * W)
        k1 = _f(s, u, b)
        k2 = _f(s + 0.5 * dt * k1, u, b)
        k3 = _f(s + 0.5 * dt * k2, u, b)
        k4 = _f(s + dt * k3, u, b)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        innov = y - xh[:, 0]
        xh = xh + dt * np.stack([xh[:, 1] + L[0] * innov, u_n + L[1] * innov], axis=1)
        xm = Phi_m @ xm + Gam_m * r0
        phis[k], us[k] = y, u
        u_prev = u
    return phis, us, W


def numba_wing_rock(parallel: bool):
    """A Numba-compiled per-run loop (one run per outer iteration; `parallel` uses prange).

    Returns `run(n_steps, Kx0, Kx1, Kr, L0, L1, r0, gamma, sigma, mu, b, a, scale, D, dt)`,
    giving φ after `n_steps` steps for every run. Scalars and tuples only in the inner loop, so
    nothing is allocated per step.
    """
    import numba

    @numba.njit(inline="always")
    def _fs(s0, s1, s2, s3, u, b):
        delta = b[0] + b[1] * s0 + b[2] * s1 + b[3] * abs(s0) * s1 + b[4] * abs(s1) * s1
        delta += b[5] * s0 * s0 * s0
        return s1, delta + u + s3, s3, F[1, 0] * s2 + F[1, 1] * s3 + s1

    @numba.njit(parallel=parallel, fastmath=False, cache=False)
    def run(n_steps, Kx0, Kx1, Kr, L0, L1, r0, gamma, sigma, mu, b, a, scale, D, dt):
        N = gamma.shape[0]
        n_buf = 3 * D + 1
        out = np.empty(N)
        for i in numba.prange(N):
            s0 = s1 = s2 = s3 = 0.0
            xh0 = xh1 = 0.0
            W = np.zeros(7)
            zeta = np.zeros(7)
            buf_y = np.zeros(n_buf)
            buf_u = np.zeros(n_buf)
            u_prev = 0.0
            g, sg, inv = gamma[i], sigma[i], 1.0 / (2.0 * mu[i])
            bb = b[i]
            for k in range(n_steps):
                y = s0
                j = k % n_buf
                buf_y[j] = y
                buf_u[j] = u_prev
                zeta[0] = 1.0
                for t in range(4):
                    zeta[1 + t] = np.tanh(0.5 * a[t] * buf_y[(k - t * D) % n_buf] / scale[t])
                for t in range(2):
                    zeta[5 + t] = np.tanh(
                        0.5 * a[4 + t] * buf_u[(k - t * D) % n_buf] / scale[4 + t]
                    )
                u_ad = 0.0
                for t in range(7):
                    u_ad += W[t] * zeta[t]
                u_n = -(Kx0 * xh0 + Kx1 * xh1) + Kr * r0
                u = u_n - u_ad
                e = y - xh0
                c = e - u_ad * inv
                for t in range(7):
                    W[t] += dt * g * (zeta[t] * c - sg * W[t])
                h = 0.5 * dt
                a0, a1, a2, a3 = _fs(s0, s1, s2, s3, u, bb)
                b0, b1, b2, b3 = _fs(s0 + h * a0, s1 + h * a1, s2 + h * a2, s3 + h * a3, u, bb)
                c0, c1, c2, c3 = _fs(s0 + h * b0, s1 + h * b1, s2 + h * b2, s3 + h * b3, u, bb)
                d0, d1, d2, d3 = _fs(s0 + dt * c0, s1 + dt * c1, s2 + dt * c2, s3 + dt * c3, u, bb)
                w = dt / 6.0
                s0 = s0 + w * (a0 + 2 * b0 + 2 * c0 + d0)
                s1 = s1 + w * (a1 + 2 * b1 + 2 * c1 + d1)
                s2 = s2 + w * (a2 + 2 * b2 + 2 * c2 + d2)
                s3 = s3 + w * (a3 + 2 * b3 + 2 * c3 + d3)
                nxh0 = xh0 + dt * (xh1 + L0 * e)
                xh1 = xh1 + dt * (u_n + L1 * e)
                xh0 = nxh0
                u_prev = u
            out[i] = s0
        return out

    return run


def _per_regressor(values, dl):
    """A basis leaf given per signal (φ, u) spread over the taps, or as given per regressor:
    the plain loops activate every tap when they read it."""
    v = np.asarray(values)
    if v.shape[0] == dl.n_regressors:
        return v
    return np.concatenate([np.full(dl.n_y_taps, v[0]), np.full(dl.n_u_taps, v[1])])
