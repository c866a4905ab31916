"""A PettingZoo ParallelEnv: N followers of one leader in one world."""

import functools
import math

import numpy as np
from pettingzoo import ParallelEnv

from . import _config
from .render import draw_flight


class ParallelFlockEnv(ParallelEnv):
    """Followers `follower_1..N` of one leader, each choosing its roll command at once.

    Each agent's observation is its z (Eq. 2), and with `flock.same_altitude` (SPEC-FLOCK.md)
    its k nearest neighbours' slots too; its reward Eq. 5 less the separation term in one
    plane. Every agent is truncated together at N_s. `infos[agent]["g"]` is Eq. 5 alone;
    in one plane `infos[agent]` also carries the episode's collisions, losses of separation
    and smallest pair distance so far.
    """

    metadata = {"name": "flock_v0", "render_modes": ["rgb_array"], "is_parallelizable": True, "render_fps": 4}

    def __init__(self, followers=2, config=None, *, family="train", start="random", render_mode=None, **overrides):
        if isinstance(followers, bool) or not isinstance(followers, int) or followers < 1:
            raise ValueError(f"followers must be a positive int, not {followers!r}")
        self._batch = _config.make_batch(config, overrides, family=family, start=start, num_worlds=1, followers=followers)
        self.render_mode = _config.check_render_mode(render_mode, self.metadata["render_modes"])
        self.possible_agents = [f"follower_{i}" for i in range(1, followers + 1)]
        self.agents = []
        self._obs_space = _config.observation_space(self._batch)
        self._act_space = _config.action_space()
        self._started = False
        self._track = []

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        self._check_agent(agent)
        return self._obs_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent):
        if agent not in self.possible_agents:
            raise ValueError(f"no agent {agent!r}: the agents are follower_1..follower_{len(self.possible_agents)}")

    @property
    def batch(self):
        return self._batch

    def reset(self, seed=None, options=None):
        seed = _config.check_seed(seed)
        if seed is None and not self._started:
            seed = int(np.random.default_rng().integers(0, 2**63))
        obs = self._batch.reset_one(0, seed)
        self._started = True
        self.agents = list(self.possible_agents)
        self._track = [self._batch.positions()[0]]
        return {a: obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions):
        if not self.agents:
            raise _config_reset_needed()
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict of agent -> action, not {type(actions).__name__}")
        extra = set(actions) - set(self.agents)
        if extra:
            raise ValueError(f"actions for agents not in the episode: {sorted(map(str, extra))}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for {', '.join(missing)}: every live agent acts each step")
        a = np.stack([_config.as_actions(actions[ag], [(1,), ()], f"{ag}'s action").reshape(1) for ag in self.agents])
        obs, reward, g, truncated, _ = self._batch.step(a.reshape(1, -1))
        done = bool(truncated[0])
        sep = self._batch.separation(0)
        infos = {}
        for i, ag in enumerate(self.agents):
            z = obs[0, i]
            info = {"g": float(g[0, i]), "rho": math.sqrt(z[0] * z[0] + z[1] * z[1])}
            if sep is not None:
                info.update(collisions=sep[0], los_substeps=sep[1], checked_substeps=sep[2], min_separation_m=sep[3])
            infos[ag] = info
        observations = {ag: obs[0, i] for i, ag in enumerate(self.agents)}
        rewards = {ag: float(reward[0, i]) for i, ag in enumerate(self.agents)}
        terminations = {ag: False for ag in self.agents}
        truncations = {ag: done for ag in self.agents}
        self._track.append(self._batch.positions()[0])
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if not self._track:
            raise _config_reset_needed()
        return draw_flight(np.stack(self._track), self._batch.band_m)

    def state(self):
        """Every UAV's (x, y, psi, phi), the leader first: (N + 1, 4)."""
        return self._batch.positions()[0]

    def close(self):
        pass


def _config_reset_needed():
    from gymnasium.error import ResetNeeded

    return ResetNeeded("the episode ended (or never started): call reset() before step()")


def parallel_env(followers=2, config=None, **kwargs):
    """The PettingZoo ParallelEnv of `followers` followers (see ParallelFlockEnv)."""
    return ParallelFlockEnv(followers=followers, config=config, **kwargs)
