"""flock's policy file from Python: write one from an actor (so `flock eval`, `flock fly` and
`flock plant formation` fly it), read one back as numpy, fly and score one."""

import numpy as np

from . import _native
from .env import FlockEnv


class Policy:
    """A policy file's actor, computed as flock's followers compute it (same bits)."""

    def __init__(self, path):
        self._p = _native.Policy(str(path))

    @property
    def inputs(self):
        return self._p.inputs

    @property
    def metadata(self):
        return self._p.metadata()

    def act(self, obs):
        """Action(s) in [-1, 1], float32: shape (1,) for one observation, (M, 1) for M."""
        z = np.asarray(obs, dtype=np.float64)
        if z.ndim == 1:
            return self._p.act(z.reshape(1, -1)).reshape(1)
        if z.ndim != 2:
            raise ValueError(f"observations of shape {z.shape}: one (inputs,) or a batch (M, inputs)")
        return self._p.act(z).reshape(-1, 1)

    __call__ = act


def save_policy(path, weights, biases, *, hidden="relu", output="tanh", input_scale=None, metadata=None, env=None):
    """Writes flock's policy file. Layer l is act(weights[l] @ x + biases[l]) with weights
    (out, in); `input_scale` multiplies the raw observation first (SPEC.md's for 6 inputs by
    default). `env` (any flock_rl environment) records the settings flock checks on load."""
    meta = {}
    if env is not None:
        meta.update(dict(_batch_of(env).policy_metadata()))
    meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
    w = [np.ascontiguousarray(x, dtype=np.float32) for x in weights]
    b = [np.ascontiguousarray(x, dtype=np.float32) for x in biases]
    scale = None if input_scale is None else np.ascontiguousarray(input_scale, dtype=np.float32)
    _native.save_policy(str(path), w, b, hidden=hidden, output=output, input_scale=scale, metadata=meta)


def _batch_of(env):
    e = env
    while not hasattr(e, "batch") and hasattr(e, "env"):
        e = e.env
    if not hasattr(e, "batch"):
        raise TypeError(f"{type(env).__name__} is not a flock_rl environment")
    return e.batch


_ACTIVATIONS = {"ReLU": "relu", "Tanh": "tanh"}


def export_torch(modules, path, **kwargs):
    """Writes a policy file from torch modules applied in order: Linear layers with one kind
    of hidden activation (ReLU or Tanh) between them, ending in Tanh or in the last Linear
    (then flown clamped to [-1, 1], as a clipped Gaussian mean)."""
    import torch.nn as tnn

    flat = []
    for m in modules:
        flat.extend(m if isinstance(m, tnn.Sequential) else [m])
    layers, acts = [], []
    for m in flat:
        if isinstance(m, tnn.Linear):
            layers.append(m)
            acts.append(None)
        elif type(m).__name__ in _ACTIVATIONS and layers and acts[-1] is None:
            acts[-1] = _ACTIVATIONS[type(m).__name__]
        elif isinstance(m, (tnn.Identity, tnn.Flatten)):
            continue
        else:
            raise ValueError(f"unsupported module {type(m).__name__}: flock's actor is Linear layers with ReLU or Tanh")
    if not layers:
        raise ValueError("no Linear layer to export")
    hidden = {a for a in acts[:-1]}
    if None in hidden or len(hidden) > 1:
        raise ValueError(f"every hidden layer needs the same activation (ReLU or Tanh), found {acts[:-1]}")
    output = acts[-1] or "identity"
    if output == "relu":
        raise ValueError("the output layer ends in ReLU: an actor's output is Tanh or the Linear layer itself")
    weights = [l.weight.detach().cpu().numpy() for l in layers]
    biases = [l.bias.detach().cpu().numpy() if l.bias is not None else np.zeros(l.out_features, np.float32) for l in layers]
    save_policy(path, weights, biases, hidden=(hidden.pop() if hidden else "relu"), output=output, **kwargs)


def export_sb3(model, path, *, env=None, input_scale=None, metadata=None):
    """Writes the deterministic actor of a Stable-Baselines3 TD3, DDPG, SAC or PPO model
    (MlpPolicy, one action) as flock's policy file. `input_scale` is the scaling the model's
    observations had (e.g. SPEC_INPUT_SCALE through a wrapper); raw z by default."""
    name = type(model).__name__
    meta = {"method": f"sb3-{name.lower()}"}
    meta.update(metadata or {})
    p = model.policy
    if name in ("TD3", "DDPG"):
        modules = [p.actor.mu]
    elif name == "SAC":
        # SAC's deterministic action is tanh of the Gaussian mean.
        import torch.nn as tnn

        modules = [p.actor.latent_pi, p.actor.mu, tnn.Tanh()]
    elif name == "PPO":
        if getattr(p, "squash_output", False):
            raise ValueError("PPO with squash_output is not supported")
        modules = [p.mlp_extractor.policy_net, p.action_net]
    else:
        raise ValueError(f"{name}: TD3, DDPG, SAC and PPO are supported")
    k = model.observation_space.shape[0]
    scale = np.ones(k, np.float32) if input_scale is None else input_scale
    export_torch(modules, path, input_scale=scale, metadata=meta, env=env)


def evaluate(policy, episodes=100, config=None, **overrides):
    """The Table 2 protocol (SPEC.md) in Python: test seeds 0..episodes-1, 120 control steps
    each, exploration off. `policy` maps an observation to an action in [-1, 1] (a Policy,
    or any callable). Returns {"g_ave", "var", "in_band", "episode_means"} as `flock eval`."""
    env = FlockEnv(config, family="test", **overrides)
    d1, d2 = env.batch.band_m
    means, inside, steps = [], 0, 0
    for s in range(episodes):
        obs, _ = env.reset(seed=s)
        total, truncated = 0.0, False
        while not truncated:
            a = np.asarray(policy(obs), dtype=np.float64).reshape(1)
            obs, _, _, truncated, info = env.step(np.clip(a, -1.0, 1.0))
            total += info["g"]
            inside += d1 <= info["rho"] <= d2
            steps += 1
        means.append(total / env.batch.episode_steps)
    # Summed in order, as flock sums them (numpy's pairwise sums round differently).
    g_ave = 0.0
    for m in means:
        g_ave += m
    g_ave /= len(means)
    var = 0.0
    for m in means:
        var += (m - g_ave) ** 2
    return {"g_ave": g_ave, "var": var / len(means), "in_band": inside / max(steps, 1), "episode_means": means}
