"""``pdejepa/Transport1D-v0``: PDE Control Gym's 1D transport PDE as a gymnasium environment.

Steps the exact affine map of :mod:`pdejepa.problems.transport1d.solver` (one control step = 1000 Gym
substeps per ``step``), with the Gym's reward (its ``TunedReward1D`` as the module transcribes
it), its termination (end of the 5 s episode) and truncation (``||u|| >= 1e10``).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pdejepa.problems.transport1d import solver as t1d
from pdejepa.problems.env_action import check_reset, one_action
from pdejepa.problems.transport1d.solver import DEFAULT_CONFIG, TransportConfig


class _History:
    """The rows of the Gym's history that ``TunedReward1D`` reads, without storing all 50,001.

    ``u[t]`` is the current state, ``u[t - window]`` the state ``window`` substeps earlier and
    ``u[:, -1]`` the boundary column, given as ``|c|`` and one ``held * |U_k|`` per step (its
    absolute sum is that of the full column), so :func:`transport1d.tuned_reward` applies as is.
    """

    def __init__(self, t: int, window: int, u_t: np.ndarray, u_win: np.ndarray, boundary: list[float]) -> None:
        self._rows = {t: u_t, t - window: u_win}
        self._boundary = np.asarray(boundary, dtype=np.float64)

    def __getitem__(self, key):
        if isinstance(key, tuple):
            if key != (slice(None), -1):
                raise KeyError(key)
            return self._boundary
        return self._rows[key]


class Transport1DEnv(gym.Env):
    """Boundary control of u_t = u_x + beta(x) u(0, t), u(1, t) = U (PDE Control Gym's
    ``TransportPDE1D`` with full sensing, as its hyperbolic example configures it).

    Observation: the state u(x) on the Gym's grid, float32 ``Box(-1e10, 1e10, (nx,))``.
    Action: by default (``normalize=True``) the Gym's normalised a in ``Box(-1, 1, (1,))``,
    U = 20 a; with ``normalize=False`` the raw boundary value U in ``Box(-20, 20, (1,))`` (the
    Gym declares [-1, 1] in both cases). As the cavity's env does, an action outside the box is
    clipped and flagged in ``info["action_clipped"]``; a NaN or infinite one, or one of the wrong
    size, raises ``ValueError``. The action is taken as float32 (the space's dtype; normalising
    runs in it, as the Gym's does on its agents' float32 actions) and U is stored as float32.

    ``reset(seed=s)`` gives ``transport1d.gym_initial_state(s)`` (the Gym's example state after
    ``np.random.seed(s)``) without touching NumPy's global generator; ``reset()`` draws the
    seed from the env's own ``np_random``.
    """

    metadata = {"render_modes": []}

    def __init__(self, normalize: bool = True, config: TransportConfig = DEFAULT_CONFIG) -> None:
        self.config = config
        if not isinstance(normalize, (bool, np.bool_)):
            raise ValueError(f"normalize must be True or False, got {normalize!r}")
        self.normalize = bool(normalize)
        self._sim = t1d.solver(config)
        high = np.full(config.nx, config.max_state_value, dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        bound = 1.0 if self.normalize else config.max_control_value
        self.action_space = spaces.Box(-bound, bound, shape=(1,), dtype=np.float32)
        self._u = None
        self._k = 0
        self._t = 0
        self._boundary: list[float] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if check_reset(seed, options):
            raise ValueError(f"unknown reset options {list(options)}: this env takes none")
        seed = None if seed is None else int(seed)  # gymnasium takes a Python int only (not np.int64)
        super().reset(seed=seed)
        draw_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        u0 = t1d.gym_initial_state(draw_seed, self.config)
        self._u = u0.astype(np.float64)
        self._k, self._t = 0, 0
        self._boundary = [float(abs(self._u[-1]))]  # the history's row 0
        return u0.copy(), {"time_index": 0, "seed": draw_seed}

    def step(self, action):
        if self._u is None:
            raise RuntimeError("call reset() before step()")
        given, clipped = one_action(action, float(self.action_space.low[0]), float(self.action_space.high[0]),
                                    "boundary value")
        # The action space's float32, as the Gym's agents pass it (the normalisation runs in it).
        a32 = np.float32(clipped)
        control = t1d.normalize_action(a32, self.config) if self.normalize else a32
        cfg, k = self.config, self._k
        u, control = self._sim.prepare(self._u, control)
        u_win, u = self._sim.step_with_window(u, control, k)
        held = cfg.step_substeps(k)
        self._t += held
        self._boundary.append(held * abs(float(control)))
        terminated = self._t >= cfg.nt - 1
        truncated = bool(np.linalg.norm(u) >= cfg.max_state_value)
        history = _History(self._t, cfg.reward_window, u, u_win, self._boundary)
        reward = t1d.tuned_reward(history, self._t, terminated, truncated, cfg)
        self._k = k + 1
        self._u = None if (terminated or truncated) else u  # the episode has ended: reset()
        info = {
            "time_index": self._t,
            "applied_action": float(control),
            "action_clipped": clipped != given,
        }
        return u.astype(np.float32), reward, terminated, truncated, info
