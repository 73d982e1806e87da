"""The settings the Gym's 1D boundary-control examples share (the transport and reaction-diffusion
PDEs): each PDE's config subclasses :class:`Gym1DConfig` with its own grid, time step and beta."""

from __future__ import annotations

from dataclasses import dataclass

from pdejepa.problems.env_action import check_positive


@dataclass(frozen=True)
class Gym1DConfig:
    """The episode and grid (set by each PDE), the action scale, the seeded draw's range,
    TunedReward1D's constants and the state-size limit (the Gym's defaults, one for both PDEs)."""

    T: float
    dt: float
    X: float
    dx: float
    control_sample_rate: float
    beta_amplitude: float  # beta(x) = amplitude cos(gamma arccos x)
    gamma: float
    max_control_value: float = 20.0  # normalize=True: U = (a + 1) * 20 - 20
    c_low: float = 1.0  # u(x, 0) = c, c ~ U(1, 10)
    c_high: float = 10.0
    truncate_penalty: float = -1e3  # TunedReward1D(int(round(T/dt)), -1e3, 3e2)
    terminate_reward: float = 300.0
    terminal_norm_limit: float = 20.0  # TunedReward1D's hard-coded "< 20"
    reward_sample_rate: float = 0.01  # TunedReward1D.reward's default, never overridden
    max_state_value: float = 1e10  # limit_pde_state_size=True

    def __post_init__(self) -> None:
        check_positive(self, ("T", "dt", "X", "dx", "control_sample_rate", "reward_sample_rate", "max_control_value",
                              "max_state_value"), f"the {type(self).__name__}")
        if not (self.dt <= self.control_sample_rate <= self.T and self.dt <= self.reward_sample_rate
                and self.c_low <= self.c_high):
            raise ValueError(f"the {type(self).__name__} needs dt <= control_sample_rate <= T, dt <= "
                             f"reward_sample_rate and c_low <= c_high, got dt={self.dt}, control_sample_rate="
                             f"{self.control_sample_rate}, T={self.T}, reward_sample_rate={self.reward_sample_rate}, "
                             f"c_low={self.c_low}, c_high={self.c_high}")

    def check_step(self, k: int) -> int:
        """``k`` when it is a control step of the episode (0..n_steps-1, ``n_steps`` the PDE's); a
        ValueError otherwise (a step past the end has no substeps left to run)."""
        if not 0 <= k < self.n_steps:
            raise ValueError(f"control step {k} is outside the episode's steps 0..{self.n_steps - 1}")
        return k

    @property
    def reward_nt(self) -> int:
        return round(self.T / self.dt)

    @property
    def n_substeps(self) -> int:
        return round(self.control_sample_rate / self.dt)

    @property
    def reward_window(self) -> int:
        return int(1 / self.reward_sample_rate)
