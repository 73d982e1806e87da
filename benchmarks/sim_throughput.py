"""Simulator throughput, side by side in one run: native Navier-Stokes steps per second, or
(``--problem transport1d``, ``--problem reaction_diffusion1d``) 1D-PDE episodes per second.

    python benchmarks/sim_throughput.py [--problem ns2d|transport1d|reaction_diffusion1d] [--quick]

ns2d rows: the plain transcription of the Gym's loop (one env, 2000 Jacobi sweeps per step),
our gymnasium env stepping one env (NumPy), and our batched torch rollout at B = 64 and 512
in float64 (and float32, and CUDA when present). transport1d rows: the plain transcription of
the Gym's substep loop (1,000 upwind substeps per action, float32 storage) against our batched
exact affine map at B = 1, 64 and 1,000, all under backstepping feedback. reaction_diffusion1d
rows: the plain transcription of the Gym's substep loop (100 explicit substeps per 1-ms action,
float32 storage) against the exact affine map stepped on the nodes (B = 64), the same episodes
stepped on the slow modes with their states (B = 64, 256) and with their returns only (B = 1, 64,
1,000, 4,096), all under the Gym example's backstepping every 1 ms. Ratios are to the plain loop.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from pdejepa.problems.ns2d.gym_env import NavierStokes2DEnv
from pdejepa.problems.ns2d.solver import rollout

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # the Gym-loop oracles live there
import ns2d_gym_loop  # noqa: E402
import reaction_diffusion1d_gym_loop  # noqa: E402
import transport1d_gym_loop  # noqa: E402

reference_rollout = ns2d_gym_loop.reference_rollout


def timed(fn, repeats: int = 3) -> float:
    """Best wall time of ``repeats`` calls (after one warm-up call)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def transport_rows(quick: bool) -> tuple[str, list[tuple[str, float]]]:
    """Episodes per second of the transport PDE under backstepping feedback."""
    from pdejepa.problems.transport1d import solver as t1d

    u0 = t1d.gym_initial_states(range(1000))
    policy = t1d.backstepping_policy()
    rows = [("plain Gym loop, 1 episode (NumPy)",
             1 / timed(lambda: transport1d_gym_loop.gym_reference_episode(u0[0], policy), repeats=1))]
    for b in (1, 64) if quick else (1, 64, 1000):
        rows.append((f"pdejepa affine map, B={b}, float64", b / timed(lambda: t1d.rollout(u0[:b], policy), repeats=2)))
    return "episodes/s", rows


def reaction_diffusion_rows(quick: bool) -> tuple[str, list[tuple[str, float]]]:
    """Episodes per second of the reaction-diffusion PDE under backstepping every 1 ms."""
    from pdejepa.problems.reaction_diffusion1d import backstepping as bs
    from pdejepa.problems.reaction_diffusion1d import solver as rd

    u0 = rd.gym_initial_states(range(4096)).astype(np.float64)
    policy, k = bs.backstepping_policy(), rd.DEFAULT_CONFIG.n_steps

    def held(b):
        return u0[:b], np.ones((b, k)), np.zeros((b, k))

    def with_states(b):
        return rd.step_rewards(*bs.feedback_rollout(*held(b)))[0].sum(1)

    rows = [("plain Gym loop, 1 episode (NumPy)",
             1 / timed(lambda: reaction_diffusion1d_gym_loop.gym_reference_episode(u0[0], policy), repeats=1))]
    n = 8 if quick else 64  # --quick: the rows run, on small batches
    rows.append((f"pdejepa affine map, B={n}, float64", n / timed(lambda: rd.rollout(u0[:n], policy), repeats=1)))
    for b in (n,) if quick else (64, 256):
        rows.append((f"pdejepa slow modes + states, B={b}",
                     b / timed(lambda b=b: with_states(b), repeats=1 if quick else 2)))
    for b in (1, n) if quick else (1, 64, 1000, 4096):
        rows.append((f"pdejepa slow modes, returns, B={b}",
                     b / timed(lambda b=b: bs.feedback_returns(*held(b)), repeats=1 if quick else 2)))
    return "episodes/s", rows


def ns2d_rows(quick: bool) -> tuple[str, list[tuple[str, float]]]:
    """Native Navier-Stokes steps per second."""
    rs = np.random.RandomState(0)
    n_ref, n_env, n_batch = (5, 50, 20) if quick else (40, 199, 100)
    f1 = rs.uniform(-5, 5, (21, 21, 2))

    rows = []
    t = timed(lambda: reference_rollout(f1, rs.uniform(0, 4, n_ref)), repeats=1)
    rows.append(("plain Gym loop, 1 env (NumPy)", n_ref / t))

    env = NavierStokes2DEnv()

    def run_env():
        env.reset(seed=0)
        for a in rs.uniform(0, 4, n_env):
            env.step(np.array([a]))

    rows.append(("pdejepa env, 1 env (NumPy)", n_env / timed(run_env)))
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        for dtype in (torch.float64, torch.float32):
            for b in (64, 512) + ((4096,) if device == "cuda" else ()):
                fb = rs.uniform(-5, 5, (b, 21, 21, 2))
                ab = rs.uniform(0, 4, (b, n_batch))
                t = timed(lambda: rollout(fb, ab, dtype=dtype, device=device), repeats=2)
                rows.append((f"pdejepa rollout, B={b}, {str(dtype)[6:]}, {device}", b * n_batch / t))
    return "steps/s", rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--problem", choices=("ns2d", "transport1d", "reaction_diffusion1d"), default="ns2d")
    parser.add_argument("--quick", action="store_true", help="fewer steps (for a smoke test)")
    args = parser.parse_args()
    rows_of = {"ns2d": ns2d_rows, "transport1d": transport_rows, "reaction_diffusion1d": reaction_diffusion_rows}
    unit, rows = rows_of[args.problem](args.quick)
    base = rows[0][1]
    print(f"{'configuration':44s} {unit:>12s} {'speed-up':>10s}")
    for name, sps in rows:
        print(f"{name:44s} {sps:12.0f} {sps / base:9.0f}x")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")


if __name__ == "__main__":
    main()
