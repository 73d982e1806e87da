"""Environments: the exact batched Navier-Stokes solver, its targets and the gymnasium env.

gymnasium is imported only for the env itself, so the solver works where it is absent.
"""

from pdejepa.envs.ns2d import DEFAULT_CONFIG, NavierStokes2D, NSConfig, NSState, rollout

ENV_ID = "pdejepa/NavierStokes2D-v0"
TRANSPORT_ENV_ID = "pdejepa/Transport1D-v0"

try:
    import gymnasium as _gym
except ImportError:  # the solver and the training path need no gymnasium
    _gym = None
else:
    if ENV_ID not in _gym.registry:
        _gym.register(id=ENV_ID, entry_point="pdejepa.envs.gym_env:NavierStokes2DEnv")
    if TRANSPORT_ENV_ID not in _gym.registry:
        _gym.register(id=TRANSPORT_ENV_ID, entry_point="pdejepa.envs.transport_env:Transport1DEnv")


def __getattr__(name):
    if name == "NavierStokes2DEnv":
        from pdejepa.envs.gym_env import NavierStokes2DEnv

        return NavierStokes2DEnv
    raise AttributeError(name)


__all__ = ["DEFAULT_CONFIG", "ENV_ID", "NSConfig", "NSState", "NavierStokes2D", "NavierStokes2DEnv", "rollout"]
