"""Baseline for `cargo bench -p learner`: one CACER-DP update (Algorithm 3) in numpy.

A straightforward implementation, as a Python researcher would write it without a deep
learning framework: float32 MLPs 6-256-256-128-1 (ReLU; actor tanh, critic linear), Adam,
D1 and D2 as priority arrays sampled with numpy's weighted choice (Eq. 10), Eq. 12 weights,
Eq. 13/14 priorities for D1 and Eq. 11 for D2. Buffers hold 6,000 (D2) and 3,000 (D1)
transitions, as the Rust bench does after its 200 warm-up episodes. Prints updates per
second (median of several runs), single thread (set OMP/OPENBLAS threads to 1).

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python3 bench/numpy_cacer_dp_update.py
"""
import argparse
import time

import numpy as np

F = np.float32


class Mlp:
    def __init__(self, sizes, out_tanh, rng):
        self.layers = []
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            b = 1.0 / np.sqrt(fan_in)
            self.layers.append([rng.uniform(-b, b, (fan_out, fan_in)).astype(F),
                                rng.uniform(-b, b, fan_out).astype(F)])
        self.out_tanh = out_tanh
        self.m = [[np.zeros_like(w), np.zeros_like(b)] for w, b in self.layers]
        self.v = [[np.zeros_like(w), np.zeros_like(b)] for w, b in self.layers]
        self.t = 0

    def forward(self, x):
        acts = [x]
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if i < len(self.layers) - 1:
                x = np.maximum(x, 0)
            elif self.out_tanh:
                x = np.tanh(x)
            acts.append(x)
        return x, acts

    def backward(self, acts, d_out):
        grads = [None] * len(self.layers)
        d = d_out
        if self.out_tanh:
            d = d * (1 - acts[-1] ** 2)
        for i in reversed(range(len(self.layers))):
            w, _ = self.layers[i]
            grads[i] = [d.T @ acts[i], d.sum(0)]
            if i > 0:
                d = (d @ w) * (acts[i] > 0)
        return grads

    def adam(self, grads, lr, b1=0.9, b2=0.999, eps=1e-8):
        self.t += 1
        c1, c2 = 1 - b1 ** self.t, 1 - b2 ** self.t
        for (p, g, m, v) in zip(self.layers, grads, self.m, self.v):
            for k in range(2):
                m[k] *= b1; m[k] += (1 - b1) * g[k]
                v[k] *= b2; v[k] += (1 - b2) * g[k] ** 2
                p[k] -= F(lr / c1) * m[k] / (np.sqrt(v[k] / F(c2)) + F(eps))


def sample(prio, n, lam, eta, rng):
    p = prio ** lam
    p /= p.sum()
    idx = rng.choice(len(p), n, p=p)
    w = (len(p) * p[idx]) ** -eta / (len(p) * p.min()) ** -eta
    return idx, w.astype(F)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    scale = np.array([0.01, 0.01] + [1 / np.pi] * 4, F)
    n2, n1 = 6000, 3000
    z2 = (rng.normal(size=(n2, 6)) * [50, 50, 1, 0.3, 0.3, 0.3]).astype(F)
    zn2 = z2 + rng.normal(size=(n2, 6)).astype(F)
    a2 = rng.uniform(-1, 1, n2).astype(F)
    g2 = -np.abs(rng.normal(size=n2) * 20).astype(F)
    p1, p2 = np.ones(n1), np.ones(n2)
    actor = Mlp([6, 256, 256, 128, 1], True, rng)
    critic = Mlp([6, 256, 256, 128, 1], False, rng)
    var, var_t, tau, gamma, nb = 0.0, 0, 0.001, F(0.95), 32
    rates = []
    for _ in range(a.runs):
        t0 = time.perf_counter()
        for _ in range(a.updates):
            # Actor half: D1 (its first n1 slots of the same data).
            idx, w = sample(p1, nb, 0.6, 0.4, rng)
            z, zn = z2[idx] * scale, zn2[idx] * scale
            vn, _ = critic.forward(zn)
            v, _ = critic.forward(z)
            delta = (g2[idx][:, None] + gamma * vn - v)[:, 0]
            for j, d in zip(idx, delta):
                var = (1 - tau) * var + tau * d * d
                var_t += 1
                corr = var / (1 - (1 - tau) ** var_t)
                p1[j] = max(d / np.sqrt(corr), 0.01)
            pos = delta > 0
            if pos.any():
                out, acts = actor.forward(z[pos])
                d_out = -2 * w[pos][:, None] * (a2[idx][pos][:, None] - out) / pos.sum()
                actor.adam(actor.backward(acts, d_out.astype(F)), 0.01)
            # Critic half: D2.
            idx, w = sample(p2, nb, 0.6, 0.4, rng)
            z, zn = z2[idx] * scale, zn2[idx] * scale
            vn, _ = critic.forward(zn)
            v, acts = critic.forward(z)
            delta = g2[idx][:, None] + gamma * vn - v
            p2[idx] = np.abs(delta[:, 0]) + 0.01
            d_out = (-2 * w[:, None] * delta / nb).astype(F)
            critic.adam(critic.backward(acts, d_out), 0.001)
        rates.append(a.updates / (time.perf_counter() - t0))
    print(f"numpy CACER-DP: {np.median(rates):.0f} updates/s (median of {a.runs})")


if __name__ == "__main__":
    main()
