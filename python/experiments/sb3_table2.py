"""Stable-Baselines3's TD3, SAC, DDPG and PPO on flock_rl.FlockEnv, scored by `flock eval`.

    python3 python/experiments/sb3_table2.py --out results/sb3 [--flock target/release/flock]

Each run trains on FlockEnv under the default environment (SPEC.md) for the default budget
(3,000 episodes = 90,000 steps), exports its deterministic actor as flock's policy file and
scores it with `flock eval` (the Table 2 protocol: test seeds 0..99, 120 steps). Runs are
resumable: a run whose result.json exists is not trained again. Writes
OUT/<algo>-seed<k>/result.json and OUT/table.md.

The observation is SPEC.md's normalised z (metres / 100, radians / pi, as flock's learner
sees it), and the exported file carries that scale, so `flock eval` feeds it raw z.
Settings: gamma = 0.95 (SPEC.md's MDP) for all; the off-policy nets 256-256-128 ReLU as
SPEC.md's, with SPEC.md's mini-batch of 32; DDPG as SPEC.md's DDPG (tau = 0.001, Gaussian
noise sigma = 0.25, Adam 1e-3, buffer 100,000, one update per step); TD3, SAC and PPO
otherwise at SB3's defaults.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ALGOS = ("td3", "sac", "ddpg", "ppo")


def make_env(seed):
    import gymnasium as gym

    import flock_rl

    scale = np.asarray(flock_rl.SPEC_INPUT_SCALE, dtype=np.float64)
    env = flock_rl.FlockEnv()
    low = np.full(env.observation_space.shape, -np.inf, dtype=np.float32)
    obs_space = gym.spaces.Box(low, -low, dtype=np.float32)
    wrapped = gym.wrappers.TransformObservation(env, lambda z: (z * scale).astype(np.float32), obs_space)
    wrapped.reset(seed=seed)
    return env, wrapped


def build(algo, env, seed):
    import stable_baselines3 as sb3
    from stable_baselines3.common.noise import NormalActionNoise

    net = dict(net_arch=[256, 256, 128])
    common = dict(gamma=0.95, seed=seed, verbose=0, device="cpu")
    # SPEC.md's mini-batch N_b = 32 for every off-policy method (SB3's default is 256,
    # which costs about 3x the time per step on one core).
    if algo == "td3":
        return sb3.TD3("MlpPolicy", env, policy_kwargs=net, batch_size=32, **common)
    if algo == "sac":
        return sb3.SAC("MlpPolicy", env, policy_kwargs=net, batch_size=32, **common)
    if algo == "ddpg":
        noise = NormalActionNoise(mean=np.zeros(1), sigma=np.full(1, 0.25))
        return sb3.DDPG(
            "MlpPolicy", env, policy_kwargs=net, tau=0.001, batch_size=32, learning_rate=1e-3,
            buffer_size=100_000, learning_starts=32, train_freq=1, gradient_steps=1, action_noise=noise, **common,
        )
    if algo == "ppo":
        return sb3.PPO("MlpPolicy", env, **common)
    raise ValueError(algo)


def run_one(algo, seed, steps, out, flock):
    import torch

    import flock_rl

    torch.set_num_threads(1)
    d = out / f"{algo}-seed{seed}"
    d.mkdir(parents=True, exist_ok=True)
    raw, env = make_env(seed)
    model = build(algo, env, seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - t0
    policy = d / "policy.safetensors"
    flock_rl.export_sb3(model, policy, env=raw, input_scale=np.asarray(flock_rl.SPEC_INPUT_SCALE, np.float32),
                        metadata={"seed": seed, "steps": steps})
    summary = d / "eval.json"
    subprocess.run([flock, "eval", "--policy", str(policy), "--summary", str(summary)], check=True, stdout=subprocess.DEVNULL)
    ev = json.loads(summary.read_text())
    # SB3's own deterministic policy on the same protocol (torch forward, its own clipping).
    sb3_eval = flock_rl.evaluate(lambda z: model.predict((z * np.asarray(flock_rl.SPEC_INPUT_SCALE)).astype(np.float32), deterministic=True)[0], episodes=100)
    result = {
        "algo": algo, "seed": seed, "steps": steps, "train_seconds": seconds,
        "g_ave": ev["g_ave"], "var": ev["var"], "in_band": ev["in_band"],
        "sb3_predict_g_ave": sb3_eval["g_ave"], "sb3_predict_in_band": sb3_eval["in_band"],
        "torch": torch.__version__, "stable_baselines3": __import__("stable_baselines3").__version__,
    }
    (d / "result.json").write_text(json.dumps(result, indent=2))
    print(f"{algo} seed {seed}: G_Ave {ev['g_ave']:.3f}, in band {100 * ev['in_band']:.1f} % ({seconds:.0f} s)", flush=True)


def table(out, algos, seeds):
    lines = ["| method | seeds | G_Ave (mean ± sd) | Var (mean) | in band (mean) | per seed G_Ave | SB3's own predict, G_Ave | train s / run |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for algo in algos:
        rs = [json.loads(p.read_text()) for s in seeds if (p := out / f"{algo}-seed{s}" / "result.json").exists()]
        if not rs:
            continue
        g = np.array([r["g_ave"] for r in rs])
        lines.append(
            f"| SB3 {algo.upper()} | {len(rs)} | {g.mean():.2f} ± {g.std():.2f} | {np.mean([r['var'] for r in rs]):.1f} | "
            f"{100 * np.mean([r['in_band'] for r in rs]):.1f} % | {', '.join(f'{x:.2f}' for x in g)} | "
            f"{np.mean([r['sb3_predict_g_ave'] for r in rs]):.2f} | {np.mean([r['train_seconds'] for r in rs]):.0f} |"
        )
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("results/sb3"))
    ap.add_argument("--flock", default=os.environ.get("FLOCK", "target/release/flock"))
    ap.add_argument("--algos", default=",".join(ALGOS))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--steps", type=int, default=90_000, help="environment steps (3,000 episodes of 30)")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    ap.add_argument("--table", action="store_true", help="only write OUT/table.md from the runs finished")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    a = ap.parse_args()
    algos = [x for x in a.algos.split(",") if x]
    bad = [x for x in algos if x not in ALGOS]
    if bad:
        sys.exit(f"unknown algorithm {bad}: choose from {', '.join(ALGOS)}")
    seeds = [int(s) for s in a.seeds.split(",") if s]
    if a.table:
        table(a.out, algos, seeds)
        return
    if a.one:
        algo, seed = a.one.split(":")
        run_one(algo, int(seed), a.steps, a.out, a.flock)
        return
    # Seed by seed, so a stopped session has every method at its first seeds.
    todo = [(al, s) for s in seeds for al in algos if not (a.out / f"{al}-seed{s}" / "result.json").exists()]
    running = []
    while todo or running:
        while todo and len(running) < a.jobs:
            al, s = todo.pop(0)
            cmd = [sys.executable, __file__, "--one", f"{al}:{s}", "--out", str(a.out), "--flock", a.flock, "--steps", str(a.steps)]
            running.append((al, s, subprocess.Popen(cmd)))
        time.sleep(2)
        for job in list(running):
            if job[2].poll() is not None:
                running.remove(job)
                if job[2].returncode != 0:
                    print(f"{job[0]} seed {job[1]} failed ({job[2].returncode})", file=sys.stderr)
    table(a.out, algos, seeds)


if __name__ == "__main__":
    main()
