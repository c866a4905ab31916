"""Checks of the flock_rl package (python/) with the field's own API checkers.

    python3 tests/python/flock_rl_checks.py CHECK [ARGS...]

gymnasium's check_env and PettingZoo's parallel_api_test / parallel_seed_test are code
nobody here wrote; the rollout and eval checks compare against the `flock` binary's output
(tests/python_env.rs passes its path). Each check prints "ok: ..." or raises.
"""

import csv
import json
import math
import sys
import tempfile
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

import flock_rl


def random_actor(path, inputs=6, seed=0, hidden="relu", output="tanh", env=None, sizes=(32, 32)):
    """A small random MLP written as flock's policy file; returns its numpy layers."""
    rng = np.random.default_rng(seed)
    dims = [inputs, *sizes, 1]
    w = [(rng.standard_normal((o, i)) / math.sqrt(i)).astype(np.float32) for i, o in zip(dims, dims[1:])]
    b = [(0.1 * rng.standard_normal(o)).astype(np.float32) for o in dims[1:]]
    flock_rl.save_policy(path, w, b, hidden=hidden, output=output, env=env)
    return w, b


def check_env():
    from gymnasium.utils.env_checker import check_env as gym_check_env

    for kwargs in ({}, {"render_mode": "rgb_array"}, {"family": "test"}, {"flock.same_altitude": True}):
        env = gym.make("flock_rl/Flock-v0", **kwargs).unwrapped
        assert isinstance(env, flock_rl.FlockEnv)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning of the checker is a failure here
            gym_check_env(env, skip_render_check=kwargs.get("render_mode") is None)
    env = flock_rl.FlockEnv()
    assert env.observation_space.shape == (6,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (1,) and env.action_space.low[0] == -1 and env.action_space.high[0] == 1
    one_plane = flock_rl.FlockEnv(**{"flock.same_altitude": True})
    assert one_plane.observation_space.shape == (26,), one_plane.observation_space
    # truncated exactly at N_s (30 training steps), never terminated.
    env.reset(seed=3)
    for t in range(1, 31):
        _, r, term, trunc, info = env.step(np.array([0.0], np.float32))
        assert not term and trunc == (t == 30), (t, term, trunc)
        assert r <= 0.0 and info["g"] == r
    img = flock_rl.FlockEnv(render_mode="rgb_array")
    img.reset(seed=0)
    for _ in range(10):
        img.step(img.action_space.sample())
    frame = img.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and (frame != 255).any()
    vec = gym.make_vec("flock_rl/Flock-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(vec, flock_rl.FlockVectorEnv) and vec.num_envs == 3
    print("ok: gymnasium check_env (4 configurations), spaces, N_s truncation, rgb_array, make and make_vec")


def check_vector():
    n, steps = 5, 75  # two autoresets of 30-step episodes
    vec = flock_rl.FlockVectorEnv(num_envs=n)
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    ref = gym.vector.SyncVectorEnv([lambda: flock_rl.FlockEnv() for _ in range(n)], autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    assert vec.observation_space == ref.observation_space and vec.action_space == ref.action_space
    o1, _ = vec.reset(seed=11)
    o2, _ = ref.reset(seed=11)
    assert np.array_equal(o1, o2) and o1.dtype == np.float64 and o1.shape == (n, 6)
    rng = np.random.default_rng(0)
    truncs = 0
    for t in range(steps):
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        r1 = vec.step(a)
        r2 = ref.step(a)
        for x, y, name in zip(r1[:4], r2[:4], ["obs", "reward", "terminated", "truncated"]):
            assert np.array_equal(x, y), (t, name, x, y)
            assert x.shape[0] == n
        assert vec.observation_space.contains(r1[0])
        truncs += int(r1[3].sum())
    assert truncs == 2 * n, truncs
    # The worlds split over threads fly the same bits.
    a_batch = [rng.uniform(-1, 1, (300, 1)) for _ in range(40)]
    outs = []
    for threads in (1, 2):
        v = flock_rl.FlockVectorEnv(num_envs=300, threads=threads)
        obs = [v.reset(seed=5)[0]] + [v.step(a)[0] for a in a_batch]
        outs.append(np.stack(obs))
    assert np.array_equal(outs[0], outs[1])
    print(f"ok: FlockVectorEnv equals SyncVectorEnv of FlockEnvs bit for bit over {steps} steps ({truncs} truncations); threads 1 = 2")


def check_pettingzoo():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    for kwargs in ({}, {"flock.same_altitude": True}):
        parallel_api_test(flock_rl.parallel_env(followers=3, **kwargs), num_cycles=200)
        parallel_seed_test(lambda: flock_rl.parallel_env(followers=3, **kwargs), num_cycles=100)
    env = flock_rl.parallel_env(followers=8, **{"flock.same_altitude": True})
    obs, _ = env.reset(seed=1)
    assert env.agents == [f"follower_{i}" for i in range(1, 9)]
    assert all(o.shape == (26,) for o in obs.values())
    # Slots hold the nearest neighbours (a non-zero presence flag in slot 1 for 8 followers).
    assert any(o[6] == 1.0 for o in obs.values())
    steps = 0
    while env.agents:
        _, rew, _, trunc, info = env.step({a: np.zeros(1, np.float32) for a in env.agents})
        steps += 1
    assert steps == 30 and "collisions" in info["follower_1"] and "min_separation_m" in info["follower_1"]
    print("ok: PettingZoo parallel_api_test and parallel_seed_test (SPEC.md and one plane), 8 followers in one plane")


def read_rollout(path):
    rows = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["role"] == "follower":
                rows[(int(r["episode"]), int(r["step"]), int(r["uav"]))] = r
    return rows


def check_rollout(flock_bin_csv, policy, family, seed, episodes):
    """The CSV `flock rollout --policy P --seed S --family F --episodes E` wrote equals a
    Python rollout of FlockEnv flown by the same file, bit for bit."""
    seed, episodes = int(seed), int(episodes)
    rows = read_rollout(flock_bin_csv)
    env = flock_rl.FlockEnv(family=family)
    pol = flock_rl.Policy(policy)
    compared = 0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed) if e == 0 else env.reset()
        step, trunc = 0, False
        while not trunc:
            row = rows[(e, step, 1)]
            # The row holds z at the decision and the reward of the step.
            z = [float(row[k]) for k in ("z1_m", "z2_m")] + [float(row[k]) for k in ("z3_deg", "z4_deg", "z5_deg", "z6_deg")]
            mine = [obs[0], obs[1]] + [math.degrees(v) for v in obs[2:6]]
            assert z == mine, (e, step, z, mine)
            obs, r, _, trunc, info = env.step(pol.act(obs))
            assert float(row["g"]) == r, (e, step, row["g"], r)
            compared += 1
            step += 1
    assert compared == len(rows), (compared, len(rows))
    print(f"ok: {compared} steps of flock rollout ({family}, seed {seed}) equal the Python rollout bit for bit")


def check_eval(flock_summary, policy, episodes):
    """`flock eval`'s G_Ave of a policy written from Python equals flock_rl.evaluate's, and
    a numpy forward pass of the layers (an independent implementation) is within 1e-4."""
    episodes = int(episodes)
    want = json.loads(Path(flock_summary).read_text())
    pol = flock_rl.Policy(policy)
    got = flock_rl.evaluate(pol, episodes=episodes)
    assert got["g_ave"] == want["g_ave"], (got["g_ave"], want["g_ave"])
    assert got["var"] == want["var"] and got["in_band"] == want["in_band"] and got["episode_means"] == want["episode_means"]
    p = flock_rl.load_policy(policy)

    def numpy_actor(z):
        x = (z * p["input_scale"].astype(np.float64)).astype(np.float32)
        for l, (w, b) in enumerate(zip(p["weights"], p["biases"])):
            x = w @ x + b
            x = np.tanh(x) if l == len(p["weights"]) - 1 else np.maximum(x, 0)
        return x

    near = flock_rl.evaluate(numpy_actor, episodes=episodes)
    assert abs(near["g_ave"] - want["g_ave"]) <= 1e-4 * abs(want["g_ave"]) + 1e-6, (near["g_ave"], want["g_ave"])
    print(f"ok: flock eval G_Ave {want['g_ave']:.6f} = flock_rl.evaluate's; numpy forward {near['g_ave']:.6f}")


def write_actor(path, output="tanh"):
    random_actor(path, output=output, env=flock_rl.FlockEnv())
    print(f"ok: wrote {path}")


def check_policy_files():
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "p.safetensors"
        w, b = random_actor(path, hidden="tanh", env=flock_rl.FlockEnv(), sizes=(16,))
        back = flock_rl.load_policy(path)
        assert back["sizes"] == [6, 16, 1] and back["hidden"] == "tanh" and back["output"] == "tanh"
        assert all(np.array_equal(x, y) for x, y in zip(w, back["weights"]))
        assert all(np.array_equal(x, y) for x, y in zip(b, back["biases"]))
        assert np.array_equal(back["input_scale"], np.asarray(flock_rl.SPEC_INPUT_SCALE, np.float32))
        assert back["metadata"]["action_bound_deg"] == "15" and back["metadata"]["observation"] == "z1..z6"
        pol = flock_rl.Policy(path)
        obs = np.random.default_rng(1).uniform(-100, 100, (64, 6))
        a = pol.act(obs)
        assert a.shape == (64, 1) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
        # An identity-output actor (a clipped Gaussian mean) is flown clamped to [-1, 1].
        random_actor(path, output="identity", sizes=(4,))
        big = flock_rl.Policy(path).act(obs * 1e3)
        assert np.all(np.abs(big) <= 1) and np.any(np.abs(big) == 1)
    print("ok: policy files round-trip through numpy; identity outputs clamp")


def expect(exc, fn, *args, **kwargs):
    try:
        fn(*args, **kwargs)
    except exc as e:
        return str(e)
    raise AssertionError(f"{fn.__name__}{args} raised nothing, {exc.__name__} was expected")


def check_bad_input():
    from gymnasium.error import Error as GymError
    from gymnasium.error import ResetNeeded

    env = flock_rl.FlockEnv()
    expect(ResetNeeded, env.step, np.zeros(1, np.float32))
    env.reset(seed=0)
    assert "shape" in expect(ValueError, env.step, np.zeros(2))
    assert "shape" in expect(ValueError, env.step, np.zeros((1, 1)))
    assert "NaN" in expect(ValueError, env.step, np.array([np.nan]))
    assert "outside" in expect(ValueError, env.step, np.array([1.5]))
    expect(ValueError, env.step, ["left"])
    expect((TypeError, GymError), env.reset, seed="7")
    expect((TypeError, GymError), env.reset, seed=1.5)
    expect(ValueError, env.reset, seed=-1)
    expect(ValueError, env.reset, seed=2**64)
    for _ in range(30):
        env.step(np.zeros(1, np.float32))
    assert "reset" in expect(ResetNeeded, env.step, np.zeros(1, np.float32))
    assert "no_such_key" in expect(ValueError, flock_rl.FlockEnv, **{"mdp.no_such_key": 1})
    assert "section.key" in expect(ValueError, flock_rl.FlockEnv, **{"nosection": 1})
    expect(ValueError, flock_rl.FlockEnv, **{"mdp.action_bound_deg": -3.0})
    expect(TypeError, flock_rl.FlockEnv, **{"mdp.action_bound_deg": [1, 2]})
    expect(ValueError, flock_rl.FlockEnv, config="/no/such/file.toml")
    expect(ValueError, flock_rl.FlockEnv, family="validation")
    expect(ValueError, flock_rl.FlockEnv, render_mode="human")
    vec = flock_rl.FlockVectorEnv(num_envs=4)
    expect(ResetNeeded, vec.step, np.zeros((4, 1)))
    vec.reset(seed=0)
    assert "shape" in expect(ValueError, vec.step, np.zeros((3, 1)))
    expect(ValueError, vec.step, np.full((4, 1), np.inf))
    expect(ValueError, vec.reset, seed=[1, 2])
    expect(ValueError, flock_rl.FlockVectorEnv, num_envs=0)
    par = flock_rl.parallel_env(followers=2)
    par.reset(seed=0)
    assert "follower_2" in expect(ValueError, par.step, {"follower_1": np.zeros(1)})
    expect(ValueError, par.step, {"follower_1": np.zeros(1), "follower_2": np.zeros(1), "follower_9": np.zeros(1)})
    expect(TypeError, par.step, [np.zeros(1), np.zeros(1)])
    expect(ValueError, par.observation_space, "leader")
    expect(ValueError, flock_rl.save_policy, "/tmp/x.safetensors", [np.zeros((4, 6))], [np.zeros(3)])
    expect(ValueError, flock_rl.save_policy, "/tmp/x.safetensors", [np.zeros((4, 6)), np.zeros((1, 5))], [np.zeros(4), np.zeros(1)])
    expect(ValueError, flock_rl.save_policy, "/tmp/x.safetensors", [np.full((1, 6), np.nan)], [np.zeros(1)])
    expect(OSError, flock_rl.load_policy, "/no/such/policy.safetensors")
    expect(OSError, flock_rl.Policy, "/no/such/policy.safetensors")
    # The environment still works after every refusal.
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    print("ok: bad input gives ValueError / TypeError / ResetNeeded / OSError, never a crash")


if __name__ == "__main__":
    name, *args = sys.argv[1:]
    globals()[name](*args)
