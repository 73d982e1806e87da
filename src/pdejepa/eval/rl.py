"""PPO and SAC baselines for the transport PDE (stable-baselines3), trained as the Gym's examples
train them (``transport1Dppo.py``, ``transport1Dsac.py``: ``MlpPolicy`` with the library's
defaults on the normalised env, 1e6 timesteps there), and run as ordinary evaluation controllers.

A trained policy is saved as its network weights in safetensors plus JSON metadata (algorithm,
timesteps, seed, versions, training time): never stable-baselines3's zip, whose loader unpickles.
Loading rebuilds the same default policy and loads the weights into it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from pdejepa import files
from pdejepa.eval.controllers import Controller
from pdejepa.problems.transport1d import TRANSPORT1D

ALGORITHMS = ("ppo", "sac")
ENV_ID = "pdejepa/Transport1D-v0"  # the normalised action a = U / 20, as the Gym's RL examples use
WEIGHTS, META = "policy.safetensors", "policy.json"
FORMAT = "pdejepa-rl-policy"


def _algorithm(name: str):
    if name not in ALGORITHMS:
        raise ValueError(f"unknown RL algorithm {name!r}; expected one of {ALGORITHMS}")
    import stable_baselines3

    return getattr(stable_baselines3, name.upper())


def _make(name: str, seed: int):
    import gymnasium as gym

    import pdejepa.envs  # noqa: F401  (registers the env)

    env = gym.make(ENV_ID)
    return _algorithm(name)("MlpPolicy", env, seed=seed, verbose=0, device="cpu")


def train_policy(name: str, timesteps: int, seed: int, out: str | Path) -> Path:
    """Train ``name`` (ppo or sac) for ``timesteps`` env steps on the normalised env and save
    its policy to ``out`` (a directory, refused when it holds a policy already)."""
    if timesteps < 1:
        raise ValueError(f"timesteps must be >= 1, got {timesteps}")
    out = Path(out)
    if (out / META).exists():
        raise FileExistsError(f"{out} holds a trained policy already; choose another --out")
    with files.exclusive(out, "RL policy"):
        model = _make(name, seed)
        tic = time.perf_counter()
        model.learn(total_timesteps=int(timesteps))
        seconds = time.perf_counter() - tic
        out.mkdir(parents=True, exist_ok=True)
        from safetensors.torch import save_file

        save_file({k: v.detach().contiguous() for k, v in model.policy.state_dict().items()}, out / WEIGHTS)
        import stable_baselines3

        files.write_json(out / META, {"format": FORMAT, "algorithm": name, "env": ENV_ID, "timesteps": int(timesteps),
                                      "seed": seed, "train_seconds": seconds, "torch_threads": torch.get_num_threads(),
                                      "stable_baselines3": stable_baselines3.__version__,
                                      "weights_sha256": files.sha256_file(out / WEIGHTS)})
    return out


def load_policy(path: str | Path):
    """(the policy network, its metadata) of a directory written by :func:`train_policy`."""
    path = Path(path)
    meta_path = path / META
    if not meta_path.is_file():
        raise FileNotFoundError(f"no trained RL policy at {path} (no {META}); train one with `pdejepa rl train`")
    meta = files.read_json(meta_path)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{path} is not a pdejepa RL policy (format tag missing or foreign)")
    if files.sha256_file(path / WEIGHTS) != meta.get("weights_sha256"):
        raise ValueError(f"{path / WEIGHTS} does not match the hash in {META}: the policy is corrupt")
    from safetensors.torch import load_file

    policy = _make(meta["algorithm"], int(meta.get("seed", 0))).policy
    policy.load_state_dict(load_file(path / WEIGHTS))
    policy.set_training_mode(False)
    return policy, meta


class PolicyController(Controller):
    """A trained policy acting on the measured state, deterministically (its mean action)."""

    problem = TRANSPORT1D
    stride = TRANSPORT1D.hold

    def __init__(self, path: str | Path) -> None:
        self.policy, self.meta = load_policy(path)
        self.name = self.meta["algorithm"]

    def act(self, measurement, t, mask=None):
        obs = np.asarray(measurement, dtype=np.float32)[..., 0]  # the env's observation: u, float32
        a, _ = self.policy.predict(obs, deterministic=True)
        return np.asarray(a, dtype=np.float64).reshape(-1) * self.problem.action_high  # U = 20 a
