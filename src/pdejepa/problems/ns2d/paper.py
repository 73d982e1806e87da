"""The numbers the paper reports, by section, as the reproduction compares against them.

Each entry is (quantity, the paper's value, True when higher is better / False when lower is /
None when neither). Values are transcribed from the paper's tables and text
(``shared/seed``); PDE Control Gym's published baselines are marked as such.
"""

from __future__ import annotations

LINEAR = {  # Table "Clean linear-reference results"
    "replay-10": ("target replay (oracle)", -18.192, 1.367, 0.00390),
    "constant-2.5-10": ("constant 2.5", -10.877, 1.410, 0.05441),
    "latent-tracking-10": ("latent-L2 MPPI (1, 0)", -22.011, 1.371, 0.02057),
    "ke-tracking-10": ("KE-probe MPPI (100, 0.05)", -21.228, 2.005, 0.01109),
    "latent-reward-50": ("latent-L2 MPPI (0.05, 0.05)", -12.084, 0.857, 0.07650),
    "ke-reward-50": ("KE-probe MPPI (1, 0.05)", -10.901, 0.911, 0.06917),
}
LINEAR_PAIRED = {"reward": 1.18, "reward_ci95": 0.20, "reward_wins": 49, "late_rmse_wins": 50}

FRONTIER = {  # Figure "linear" and its text, ten matched episodes
    "ke_reward_beta1": -11.78, "latent_reward": -12.78,
    "ke_late_rmse_beta1": 0.0699, "latent_late_rmse": 0.0771, "ke_late_rmse_beta100": 0.0111,
}

# Table "Native-reward comparison": the Gym's published values (zero initial state) and ours
PUBLISHED_NATIVE = {"ppo": -5.370, "optimal": -7.931, "sac": -17.829}
PAPER_NATIVE = {"ke-reward": -10.901, "latent-reward": -12.084}

PULSE = {  # Table "Performance on three aperiodic target trajectories": reward, late, final, late KE RMSE
    ("A", "latent-tracking"): (-16.787, 0.04872, 0.02476, 0.05097),
    ("A", "ke-aperiodic"): (-16.044, 0.02037, 0.01110, 0.02083),
    ("B", "latent-tracking"): (-14.502, 0.04963, 0.04048, 0.04730),
    ("B", "ke-aperiodic"): (-14.721, 0.02486, 0.00980, 0.02646),
    ("C", "latent-tracking"): (-13.963, 0.04224, 0.03812, 0.03845),
    ("C", "ke-aperiodic"): (-14.970, 0.02088, 0.01330, 0.02006),
    ("pooled", "latent-tracking"): (-15.084, 0.04687, 0.03445, 0.04557),
    ("pooled", "ke-aperiodic"): (-15.245, 0.02204, 0.01140, 0.02245),
}
AUDIT_A_NEAREST = 0.311

REGULATION = {"ke_relative_error_pct": 2.66, "constant_2.0_relative_error_pct": 37.7, "steady_action": 2.491,
              "steady_action_ci": 0.044, "latent_steady_field_rmse": 0.022}

CORRUPTION = {"field_clean": 0.022, "field_noise_15": 0.082, "ke_clean_pct": 2.7,
              "ke_noise_pct": (46.0, 64.0), "ke_missing_pct": (60.0, 85.0)}
