"""Benchmark: `jaxmrac.design.mu_bar` on a random stable 45-state system (target < 2 s, 2 cores).

Run:  python benchmarks/bench_mu_bar.py  [--n 45] [--m 3] [--repeat 5] [--seed 0]

The system (seeded): A_e Hurwitz with eigenvalues spread over two decades plus lightly damped
modes, m inputs, m outputs, C_e = M0 C with the optimal map (2.29), Q0 = I. Prints
mu_bar, the time of each call and the best/median, and, as an independent check, the
frequency-domain value 1 / max_w lambda_max(Phi(w)) on a dense grid (an upper bound that
approaches mu_bar from above as the grid refines).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def make_system(n: int, m: int, seed: int):
    """Random (A_e, B, C_e, Q0): A_e Hurwitz with eigenvalues spread over about two decades,
    C_e = M0 C with the optimal output map (2.29), Q0 = I — the way the thesis sets it up."""
    from jaxmrac.design import optimal_output_map

    rng = np.random.default_rng(seed)
    # modes: real poles and complex pairs with damping 0.05-0.7 and |s| in [0.1, 10], in a
    # random orthonormal basis
    D = np.zeros((n, n))
    i = 0
    while i < n:
        wn = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
        if i + 1 < n and rng.random() < 0.7:
            z = float(rng.uniform(0.05, 0.7))
            sig, wd = z * wn, wn * np.sqrt(1.0 - z * z)
            D[i : i + 2, i : i + 2] = [[-sig, wd], [-wd, -sig]]
            i += 2
        else:
            D[i, i] = -wn
            i += 1
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    Ae = U @ D @ U.T
    B = rng.standard_normal((n, m)) / np.sqrt(n)
    C = rng.standard_normal((m, n)) / np.sqrt(n)
    Q0 = np.eye(n)
    M0 = optimal_output_map(C, B, Ae, Q0)
    return Ae, B, M0 @ C, Q0


def frequency_reference(Ae, B, Ce, Q0, n_grid: int = 4000) -> float:
    """1 / max_w lambda_max(G* Q0 G - T - T*) on a log grid (KYP characterisation of mu_bar)."""
    n = Ae.shape[0]
    w = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, n_grid)])
    G = np.linalg.solve(
        1j * w[:, None, None] * np.eye(n) - Ae, np.broadcast_to(B, (w.size, *B.shape))
    )
    T = Ce @ G
    Phi = np.conj(np.swapaxes(G, 1, 2)) @ Q0 @ G - T - np.conj(np.swapaxes(T, 1, 2))
    peak = float(np.max(np.linalg.eigvalsh(0.5 * (Phi + np.conj(np.swapaxes(Phi, 1, 2))))[:, -1]))
    return 1.0 / peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=45)
    ap.add_argument("--m", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from jaxmrac.design import mu_bar

    Ae, B, C, Q0 = make_system(args.n, args.m, args.seed)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        mb = mu_bar(Ae, B, C, Q0)
        times.append(time.perf_counter() - t0)
    ref = frequency_reference(Ae, B, C, Q0)
    print(f"system: n={args.n}, m=p={args.m}, seed={args.seed}; cpus={os.cpu_count()}")
    print(f"mu_bar = {mb:.8g}   (frequency-grid reference {ref:.8g}, ratio {ref / mb:.6f})")
    print(
        "time per call: "
        + ", ".join(f"{t * 1e3:.1f} ms" for t in times)
        + f"   best {min(times) * 1e3:.1f} ms, median {statistics.median(times) * 1e3:.1f} ms"
        + "   (target < 2000 ms)"
    )


if __name__ == "__main__":
    main()
