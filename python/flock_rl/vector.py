"""FlockVectorEnv: B worlds of one follower, stepped in Rust in one call."""

import os

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _config


class FlockVectorEnv(VectorEnv):
    """`num_envs` FlockEnvs in one: actions (B, 1) in, observations (B, 6), rewards,
    terminations and truncations (B,) out, no Python loop over the worlds.

    Autoreset NEXT_STEP (gymnasium's default): the step after an env's truncation starts
    its next episode, returns its first observation and reward 0, and ignores its action.
    `reset(seed=s)` gives env i run seed s + i (as SyncVectorEnv does with FlockEnvs), each
    autoreset the next episode of that seed. `threads` splits the worlds over cores
    (default: all of them from 256 worlds on); the bits do not depend on it.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs=1, config=None, *, family="train", start="random", threads=None, **overrides):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, not {num_envs!r}")
        if threads is None:
            threads = min(os.cpu_count() or 1, 8) if num_envs >= 256 else 1
        self._batch = _config.make_batch(
            config, overrides, family=family, start=start, num_worlds=num_envs, followers=1, autoreset=True, threads=threads
        )
        self.num_envs = num_envs
        self.single_observation_space = _config.observation_space(self._batch)
        self.single_action_space = _config.action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._started = False
        self._all_ones = np.ones(num_envs, dtype=bool)

    @property
    def batch(self):
        return self._batch

    def reset(self, *, seed=None, options=None):
        if seed is None:
            seeds = None
            if not self._started:
                super().reset(seed=None)
                first = int(self.np_random.integers(0, 2**63))
                seeds = [first + i for i in range(self.num_envs)]
        elif isinstance(seed, int) and not isinstance(seed, bool):
            _config.check_seed(seed + self.num_envs - 1)
            super().reset(seed=seed)
            seeds = [seed + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs:
                raise ValueError(f"{len(seed)} seeds for {self.num_envs} envs")
            seeds = [_config.check_seed(s) for s in seed]
            if any(s is None for s in seeds):
                raise ValueError("every env needs a seed when seeds are given as a list")
            super().reset(seed=seeds[0])
        else:
            raise TypeError(f"seed must be an int, a list of ints or None, not {type(seed).__name__}")
        obs = self._batch.reset(seeds)[:, 0, :]
        self._started = True
        return obs, {}

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        n = self.num_envs
        a = _config.as_actions(actions, [(n, 1), (n,)], "actions")
        obs, reward, g, truncated, _ = self._batch.step(a)
        terminated = np.zeros(n, dtype=bool)
        info = {"g": g[:, 0], "_g": self._all_ones}
        return obs[:, 0, :], reward[:, 0], terminated, truncated, info
