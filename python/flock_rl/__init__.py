"""flock_rl: Gymnasium and PettingZoo environments over flock's Rust simulator.

    import flock_rl
    env = flock_rl.FlockEnv()                      # one follower, SPEC.md's MDP
    env = gymnasium.make("flock_rl/Flock-v0")      # the same, registered
    envs = flock_rl.FlockVectorEnv(num_envs=1024)  # 1024 worlds stepped in one call
    flock = flock_rl.parallel_env(followers=8)     # PettingZoo, 8 followers of one leader

Every class takes `config=` (a TOML file as flock's commands read it, or a dict of
sections) and `section.key` overrides, e.g. `FlockEnv(**{"mdp.action_bound_deg": 10})`.
"""

import gymnasium

from ._native import SPEC_INPUT_SCALE, Batch, config_toml, load_policy
from .env import FlockEnv
from .parallel import ParallelFlockEnv, parallel_env
from .policy import Policy, evaluate, export_sb3, export_torch, save_policy
from .vector import FlockVectorEnv

# gymnasium.make("flock_rl/Flock-v0") and gymnasium.make_vec(..., vectorization_mode=
# "vector_entry_point") build these; N_s truncates inside the env, so no TimeLimit is added.
gymnasium.register(
    id="flock_rl/Flock-v0",
    entry_point="flock_rl.env:FlockEnv",
    vector_entry_point="flock_rl.vector:FlockVectorEnv",
)

__all__ = [
    "Batch",
    "FlockEnv",
    "FlockVectorEnv",
    "ParallelFlockEnv",
    "Policy",
    "SPEC_INPUT_SCALE",
    "config_toml",
    "evaluate",
    "export_sb3",
    "export_torch",
    "load_policy",
    "parallel_env",
    "save_policy",
]
