"""FlockEnv: one follower of SPEC.md's MDP as a gymnasium.Env."""

import math

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from . import _config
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
        self._batch = _config.make_batch(config, overrides, family=family, start=start, num_worlds=1, followers=1)
        self.render_mode = _config.check_render_mode(render_mode, self.metadata["render_modes"])
        self.observation_space = _config.observation_space(self._batch)
        self.action_space = _config.action_space()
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
