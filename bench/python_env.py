"""Follower control steps per second from Python (BENCHMARKS.md, issue 25), in one sitting:
flock_rl.FlockEnv stepped one call per step, flock_rl.FlockVectorEnv at B = 1, 64, 1024 (one
call steps B worlds), and the numpy world step of bench/numpy_world_step.py over the same B
(the same Eq. 1 RK4 and disturbance draws, vectorised over B; no observation or reward).
Each figure is the median of --runs runs; actions are drawn before the clock starts.

    python3 bench/python_env.py [--runs 5] [--json]

flock's own Rust rate (no Python) is `cargo bench -p simulator --bench world_step`
(world_step/1_followers); bench/python_env.sh runs both.
"""

import argparse
import json
import os
import sys
import time

# One BLAS thread: numpy's idle BLAS workers spin on the cores the simulator steps on.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import flock_rl  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy_world_step  # noqa: E402


def median_rate(fn, runs):
    rates = [fn() for _ in range(runs)]
    return float(np.median(rates))


def flock_env(steps):
    env = flock_rl.FlockEnv()
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 1)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        _, _, _, trunc, _ = env.step(a)
        if trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vector_env(b, steps, threads):
    env = flock_rl.FlockVectorEnv(num_envs=b, threads=threads)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, b, 1)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * b / (time.perf_counter() - t0)


def numpy_steps(b, steps):
    rng = np.random.default_rng(0)
    n = 2 * b  # a leader and a follower per world, as one array
    state = np.zeros((5, n))
    state[2] = rng.uniform(-np.pi, np.pi, n)
    setpoint = np.full(n, 0.1)
    t0 = time.perf_counter()
    for _ in range(steps):
        state = numpy_world_step.step(state, rng, setpoint)
    return steps * b / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    rows = [("FlockEnv (one env, one call per step)", median_rate(lambda: flock_env(20_000), a.runs), None)]
    for b, steps in ((1, 20_000), (64, 3_000), (1024, 400)):
        rows.append((f"FlockVectorEnv B={b}, 1 thread", median_rate(lambda: vector_env(b, steps, 1), a.runs), None))
        if b == 1024 and cores > 1:
            rows.append((f"FlockVectorEnv B={b}, {cores} threads", median_rate(lambda: vector_env(b, steps, cores), a.runs), None))
        rows.append((f"numpy world step B={b}", median_rate(lambda: numpy_steps(b, max(steps // 10, 20)), a.runs), None))
    if a.json:
        print(json.dumps({name: rate for name, rate, _ in rows}, indent=2))
        return
    print(f"follower control steps/s from Python, median of {a.runs} runs ({cores} cores)")
    for name, rate, _ in rows:
        print(f"{name:44s} {rate:14,.0f}")


if __name__ == "__main__":
    main()
