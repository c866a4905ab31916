"""The arguments every environment shares: a config file or dict, and section.key overrides."""

import os

import numpy as np
from gymnasium import spaces

from ._native import Batch
from collections.abc import Mapping

FAMILIES = ("train", "test")
STARTS = ("random", "at-leader")


def _flatten(d, prefix, out):
    for k, v in d.items():
        if not isinstance(k, str):
            raise TypeError(f"config keys must be strings, not {type(k).__name__}")
        if isinstance(v, Mapping):
            _flatten(v, f"{prefix}{k}.", out)
        else:
            out[f"{prefix}{k}"] = v


def split_config(config, overrides):
    """(path or None, {"section.key": value}) for the native Batch."""
    path, flat = None, {}
    if config is None:
        pass
    elif isinstance(config, (str, os.PathLike)):
        path = os.fspath(config)
    elif isinstance(config, Mapping):
        _flatten(config, "", flat)
    else:
        raise TypeError(f"config must be a TOML file's path or a dict of sections, not {type(config).__name__}")
    _flatten(overrides or {}, "", flat)
    return path, flat


def check_choice(name, value, allowed):
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, not {value!r}")
    return value


def check_seed(seed):
    """A seed as gymnasium takes it, in the u64 range flock's seeds have."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise TypeError(f"seed must be an int (or None), not {type(seed).__name__}")
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be in [0, 2**64), not {seed}")
    return seed


def as_actions(actions, shapes, what):
    """Actions as a float64 array of shapes[0] (any of `shapes` is accepted), finite and in
    the action space [-1, 1]; otherwise a ValueError naming the problem."""
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: cannot be read as numbers ({e})") from None
    if a.shape not in shapes:
        raise ValueError(f"{what} of shape {a.shape}: expected {shapes[0]}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} holds NaN or infinity: {a.tolist()}")
    if np.any(np.abs(a) > 1.0):
        raise ValueError(f"{what} {a.tolist()} is outside the action space Box(-1, 1)")
    return a.reshape(shapes[0])


def make_batch(config, overrides, *, family, start, **kwargs):
    """The native engine of an environment, its arguments checked."""
    path, flat = split_config(config, overrides)
    return Batch(
        family=check_choice("family", family, FAMILIES),
        start=check_choice("start", start, STARTS),
        config=path,
        overrides=flat,
        **kwargs,
    )


def check_render_mode(render_mode, modes):
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, not {render_mode!r}")
    return render_mode


def observation_space(batch):
    """One follower's observation: z raw (m, rad), then any neighbour slots, float64."""
    low, high = batch.observation_bounds()
    return spaces.Box(np.array(low), np.array(high), dtype=np.float64)


def action_space():
    """One follower's action a in [-1, 1] (Eq. 3 scales it by the action bound)."""
    return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
