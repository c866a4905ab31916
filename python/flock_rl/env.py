"""FlockEnv: one follower of SPEC.md's MDP as a gymnasium.Env."""

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from . import _config
from ._native import Batch
from .render import draw_flight


class FlockEnv(gym.Env):
    """One follower holding station 40-65 m from the leader (the paper's MDP, SPEC.md).

    Observation: z of Eq. 2 raw (m and rad), Box of 6 float64 (6 + 5 k in one plane).
    Action: Box(-1, 1, (1,)); the roll command is a x the action bound (Eq. 3), the
    setpoint clamp(phi + a_r) (Eq. 4). Reward: Eq. 5 (less SPEC-FLOCK.md's separation
    term in one plane); `info["g"]` is Eq. 5 alone. `truncated` at N_s, never `terminated`.

    `reset(seed=s)` flies episode 0 of run seed s, and each `reset()` after it the next
    episode, as `flock rollout --seed s --episodes E` does (test seeds s, s + 1, ... with
    family="test", the Table 2 protocol's episodes).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, config=None, *, family="train", start="random", render_mode=None, **overrides):
        path, flat = _config.split_config(config, overrides)
        self._batch = Batch(
            num_worlds=1,
            followers=1,
            family=_config.check_choice("family", family, _config.FAMILIES),
            start=_config.check_choice("start", start, _config.STARTS),
            config=path,
            overrides=flat,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(*map(np.array, self._batch.observation_bounds()), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.metadata = dict(self.metadata, render_fps=max(1, round(4 / self._batch.control_period_s)))
        self._phase = "unstarted"
        self._track = []

    @property
    def config_toml(self):
        """Every key of the configuration flown, as TOML."""
        return self._batch.config_toml

    @property
    def batch(self):
        """The native engine (for policy metadata and positions)."""
        return self._batch

    def reset(self, *, seed=None, options=None):
        seed = _config.check_seed(seed)
        super().reset(seed=seed)
        if seed is None and self._phase == "unstarted":
            # gymnasium's convention: an unseeded first reset draws a seed.
            seed = int(self.np_random.integers(0, 2**63))
        obs = self._batch.reset_one(0, seed)[0]
        self._phase = "running"
        self._track = [self._batch.positions()[0]]
        seed_now, episode = self._batch.episodes()[0]
        return obs, {"seed": seed_now, "episode": episode}

    def step(self, action):
        if self._phase == "unstarted":
            raise ResetNeeded("call reset() before step()")
        if self._phase == "ended":
            raise ResetNeeded("the episode ended (truncated at N_s): call reset() before step()")
        a = _config.as_actions(action, [(1,)], "action")
        obs, reward, g, truncated, _ = self._batch.step(a.reshape(1, 1))
        z = obs[0, 0]
        truncated = bool(truncated[0])
        if truncated:
            self._phase = "ended"
        self._track.append(self._batch.positions()[0])
        info = {"g": float(g[0, 0]), "rho": math.sqrt(z[0] * z[0] + z[1] * z[1])}
        return z, float(reward[0, 0]), False, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if not self._track:
            raise ResetNeeded("call reset() before render()")
        return draw_flight(np.stack(self._track), self._batch.band_m)
