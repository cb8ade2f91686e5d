"""Plain-loop baselines of the wing-rock closed loop (thesis §2.4), independent of jaxmrac.

The same sampled-data semantics as `jaxmrac.simulate` (DESIGN.md §3), written out by hand:
delay-line adaptive law (2.23) with the basis (2.72), forward-Euler observer and weights, RK4
plant with `u` held. Used (1) by `tests/test_reference_loop.py` as an independent reference for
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
    """A Numba-compiled per-run loop (one run per outer iteration; `parallel` uses prange)."""
    import numba

    @numba.njit(parallel=parallel, fastmath=False, cache=False)
    def run(n_steps, Kx0, Kx1, Kr, L0, L1, r0, gamma, sigma, mu, b, a, scale, D, dt):
        N = gamma.shape[0]
        n_buf = 3 * D + 1
        out = np.empty(N)
        for i in numba.prange(N):
            s = np.zeros(4)
            xh0 = 0.0
            xh1 = 0.0
            W = np.zeros(7)
            zeta = np.zeros(7)
            buf_y = np.zeros(n_buf)
            buf_u = np.zeros(n_buf)
            u_prev = 0.0
            for k in range(n_steps):
                y = s[0]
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
                g = gamma[i]
                c = e - u_ad / (2.0 * mu[i])
                for t in range(7):
                    W[t] += dt * g * (zeta[t] * c - sigma[i] * W[t])
                bb = b[i]
                k1 = _fs(s, u, bb)
                k2 = _fs(s + 0.5 * dt * k1, u, bb)
                k3 = _fs(s + 0.5 * dt * k2, u, bb)
                k4 = _fs(s + dt * k3, u, bb)
                s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
                innov = y - xh0
                nxh0 = xh0 + dt * (xh1 + L0 * innov)
                xh1 = xh1 + dt * (u_n + L1 * innov)
                xh0 = nxh0
                u_prev = u
            out[i] = s[0]
        return out

    @numba.njit(inline="always")
    def _fs(s, u, b):
        phi, p, xd1, xd2 = s[0], s[1], s[2], s[3]
        delta = (
            b[0] + b[1] * phi + b[2] * p + b[3] * abs(phi) * p + b[4] * abs(p) * p + b[5] * phi**3
        )
        out = np.empty(4)
        out[0] = p
        out[1] = delta + u + xd2
        out[2] = xd2
        out[3] = -0.0004 * xd1 - 0.0320 * xd2 + p
        return out

    return run
