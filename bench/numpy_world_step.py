"""Baseline for `cargo bench -p simulator`: the same control step in numpy.

One control step = draw the six disturbances of every UAV, then 20 RK4 substeps of
Eq. 1 for every UAV, then wrap the headings, vectorised over E environments of one
leader and F followers each (all UAVs in one array). Prints follower control steps
per second (median of several runs).

    python3 bench/numpy_world_step.py --envs 64 --followers 1
    python3 bench/numpy_world_step.py --envs 1 --followers 64
"""
import argparse
import time

import numpy as np

G = 9.8


def step(state, rng, setpoint, dt=0.05, substeps=20):
    n = state.shape[1]
    s = 10.0 + 0.8 * rng.standard_normal(n)
    ex = rng.standard_normal(n)
    ey = rng.standard_normal(n)
    ep = np.deg2rad(1.0) * rng.standard_normal(n)
    wn = 6.3 + 0.1 * rng.standard_normal(n)
    zeta = 0.5561 + 0.01 * rng.standard_normal(n)
    gs, w2, zw2 = G / s, wn * wn, 2.0 * zeta * wn

    def deriv(y):
        psi, phi, p = y[2], y[3], y[4]
        return np.stack([s * np.cos(psi) + ex, s * np.sin(psi) + ey,
                         -gs * np.tan(phi) + ep, p, w2 * (setpoint - phi) - zw2 * p])

    for _ in range(substeps):
        k1 = deriv(state)
        k2 = deriv(state + 0.5 * dt * k1)
        k3 = deriv(state + 0.5 * dt * k2)
        k4 = deriv(state + dt * k3)
        state = state + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    state[2] = (state[2] + np.pi) % (2.0 * np.pi) - np.pi
    return state


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--followers", type=int, default=1)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    n = a.envs * (a.followers + 1)
    rng = np.random.default_rng(0)
    rates = []
    for _ in range(a.runs):
        state = np.zeros((5, n))
        state[2] = rng.uniform(-np.pi, np.pi, n)
        setpoint = np.full(n, 0.1)
        t0 = time.perf_counter()
        for _ in range(a.steps):
            state = step(state, rng, setpoint)
        rates.append(a.steps * a.envs * a.followers / (time.perf_counter() - t0))
    print(f"numpy envs={a.envs} followers={a.followers}: "
          f"{np.median(rates):.0f} follower control steps/s (median of {a.runs})")


if __name__ == "__main__":
    main()
