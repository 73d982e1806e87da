"""PPO and SAC baselines (stable-baselines3) for both problems, trained as PDE Control Gym's
examples train them (``MlpPolicy`` with the library's defaults: the cavity's ``NS2Dppo.py`` /
``NS2Dsac.py`` with 2e5 timesteps, the transport's ``transport1Dppo.py`` / ``transport1Dsac.py``
with 1e6 there), and run as ordinary evaluation controllers.

Every policy acts in [-1, 1]: the transport env's normalised action (U = 20 a), and the cavity's
lid speed rescaled by gymnasium's ``RescaleAction`` (SB3's Gaussian policies start at 0; on
[0, 4] they learn a lid near 0). Episodes start from the Gym's seeded initial states
(``gym-seeded``) or, for the cavity, from the quiescent one (``zero``, the Gym's published
protocol).

A trained policy is saved as its network weights in safetensors plus JSON metadata (algorithm,
problem, initial-state protocol, timesteps, seed, versions, training time): never
stable-baselines3's zip, whose loader unpickles. Loading rebuilds the same default policy and
loads the weights into it.
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium
import numpy as np
import torch

from pdejepa import files
from pdejepa.eval.controllers import Controller
from pdejepa.limits import MAX_GYM_SEED, check_int
from pdejepa.problem import PROBLEMS, get_problem

ALGORITHMS = ("ppo", "sac")
INITIALS = ("gym-seeded", "zero")
WEIGHTS, META = "policy.safetensors", "policy.json"
FORMAT = "pdejepa-rl-policy"


def stable_baselines3_module():
    """The optional RL dependency, with the install line when it is absent."""
    try:
        import stable_baselines3
    except ImportError:
        raise ModuleNotFoundError("the PPO / SAC baselines need stable-baselines3: pip install -e '.[rl]' "
                          "(or pip install 'pdejepa[rl]')") from None
    return stable_baselines3


def _algorithm(name: str):
    if name not in ALGORITHMS:
        raise ValueError(f"unknown RL algorithm {name!r}; expected one of {ALGORITHMS}")
    return getattr(stable_baselines3_module(), name.upper())


def make_env(problem: str, initial: str = "gym-seeded"):
    """The problem's gymnasium env with actions in [-1, 1], starting from ``initial`` states."""
    spec = get_problem(problem).rl
    if spec is None:
        raise ValueError(f"no RL env for problem {problem!r}")
    if initial not in INITIALS:
        raise ValueError(f"unknown initial-state protocol {initial!r}; expected one of {INITIALS}")
    if initial not in spec.initials:
        raise ValueError(f"{problem}'s RL episodes start from {' or '.join(spec.initials)} states, not {initial}")
    env = gymnasium.make(spec.env_id)
    if spec.rescale:
        env = gymnasium.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    if initial == "zero":
        env = ZeroStart(env)
    return env


class ZeroStart(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Every episode from the quiescent state (zero velocity and pressure). A class of the module
    that records its arguments, so that gymnasium's checker (and a copy) can rebuild it."""

    def __init__(self, env) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.Wrapper.__init__(self, env)

    def reset(self, *, seed=None, options=None):
        zero = np.zeros(self.observation_space.shape)
        return self.env.reset(seed=seed, options={**(options or {}), "initial_fields": zero})


def _make(name: str, seed: int, problem: str, initial: str):
    return _algorithm(name)("MlpPolicy", make_env(problem, initial), seed=seed, verbose=0, device="cpu")


def train_policy(name: str, timesteps: int, seed: int, out: str | Path, problem: str,
                 initial: str = "gym-seeded") -> Path:
    """Train ``name`` (ppo or sac) for ``timesteps`` env steps on ``problem``'s env (actions in
    [-1, 1], episodes from ``initial`` states) and save its policy to ``out`` (a directory,
    refused when it holds a policy already)."""
    if timesteps < 1:
        raise ValueError(f"timesteps must be >= 1, got {timesteps}")
    out = Path(out)
    if (out / META).exists():
        raise FileExistsError(f"{out} holds a trained policy already; choose another --out")
    files.check_output_kind(out, "RL policy")
    with files.exclusive(out, "RL policy"):
        model = _make(name, seed, problem, initial)
        tic = time.perf_counter()
        model.learn(total_timesteps=int(timesteps))
        seconds = time.perf_counter() - tic
        files.make_folder(out)
        files.save_tensors({k: v.detach().contiguous() for k, v in model.policy.state_dict().items()}, out / WEIGHTS)
        stable_baselines3 = stable_baselines3_module()

        files.write_json(out / META, {"format": FORMAT, "algorithm": name, "problem": problem, "initial": initial,
                                      "env": get_problem(problem).rl.env_id, "timesteps": int(timesteps),
                                      # (whole rollouts: PPO collects n_steps env steps before its first update)
                                      "timesteps_trained": int(model.num_timesteps),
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

    if "problem" not in meta:  # an older policy names only its env
        owners = [p.name for p in PROBLEMS.values() if p.rl is not None and p.rl.env_id == meta.get("env")]
        if len(owners) != 1:
            raise ValueError(f"{meta_path} names no problem and no known env ({meta.get('env')!r})")
        meta = {**meta, "problem": owners[0]}
    meta = {"initial": "gym-seeded", **meta}
    for key, allowed in (("algorithm", ALGORITHMS), ("problem", tuple(PROBLEMS)), ("initial", INITIALS)):
        if meta.get(key) not in allowed:
            raise ValueError(f"{meta_path}: {key} must be one of {', '.join(allowed)}, got {meta.get(key)!r}")
    seed = check_int(meta.get("seed", 0), f"{meta_path}: seed", 0, MAX_GYM_SEED)
    policy = _make(meta["algorithm"], seed, meta["problem"], meta["initial"]).policy
    try:
        policy.load_state_dict(load_file(path / WEIGHTS))
    except (RuntimeError, KeyError) as e:  # a JSON that names another algorithm or problem than its weights
        raise ValueError(f"{path / WEIGHTS} does not fit the {meta['algorithm']} policy of {meta['problem']} that "
                         f"{META} describes ({str(e).splitlines()[0]}); the directory is inconsistent") from None
    policy.set_training_mode(False)
    return policy, meta


class PolicyController(Controller):
    """A trained policy acting on the measured state, deterministically (its mean action), every
    env step (the cavity's: each native step, as the Gym's agents act)."""

    def __init__(self, path: str | Path) -> None:
        self.policy, self.meta = load_policy(path)
        self.name = self.meta["algorithm"]
        self.problem = get_problem(self.meta["problem"])
        self.stride = self.problem.rl.env_step_hold or self.problem.hold

    def act(self, measurement, t, mask=None):
        obs = np.asarray(measurement, dtype=np.float32)
        obs = obs.reshape((obs.shape[0],) + self.policy.observation_space.shape)  # the env's observation
        a, _ = self.policy.predict(obs, deterministic=True)
        a = np.clip(np.asarray(a, dtype=np.float64).reshape(-1), -1.0, 1.0)
        return self.problem.action_center + self.problem.action_half_range * a  # [-1, 1] -> the problem's box
