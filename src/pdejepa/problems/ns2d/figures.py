"""The paper's figures from the reproduction's results: mean with 95% Student's t bands or bars."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdejepa import files
from pdejepa.eval.report import band
from pdejepa.problems.ns2d import NS2D
from pdejepa.stats import t_half_widths



def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ci(values: np.ndarray) -> float:
    """The 95% t half-width of a mean over episodes (0 for one episode)."""
    return float(t_half_widths(np.asarray(values)[:, None])[0])


def _episodes(res: dict, key: str) -> np.ndarray:
    return np.array([e[key] for e in res["episodes"]], dtype=np.float64)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    out = files.save_figure(fig, path, dpi=110)
    _plt().close(fig)
    return out


def frontier(per_beta: dict, latent: dict, path: Path) -> Path:
    """Reward and late field RMSE against beta, the matched latent-L2 mean and CI as a dashed
    line and band, beta = 1 circled."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    betas = np.array(sorted(per_beta))
    for ax, key, name in zip(axes, ("native_reward", "late_field_rmse"), ("mean reward", "late field RMSE")):
        rows = [_episodes(per_beta[b], key) for b in betas]
        m, h = np.array([r.mean() for r in rows]), np.array([_ci(r) for r in rows])
        ax.errorbar(betas, m, yerr=h, fmt="o-", color="C3", capsize=3, label="KE planning (β, 0.05)")
        lat = _episodes(latent, key)
        lm, lh = lat.mean(), _ci(lat)
        ax.axhline(lm, color="C0", ls="--", label="latent-L2 (0.05, 0.05)")
        ax.axhspan(lm - lh, lm + lh, color="C0", alpha=0.15)
        if 1 in per_beta:
            ax.plot([1], [m[list(betas).index(1)]], "o", ms=14, mfc="none", mec="k")
        ax.set(xscale="log", xlabel="KE cost scale β", ylabel=name)
        ax.legend(fontsize=8)
    return _save(fig, path)


def tracking(by: dict, signals, planners, path: Path) -> Path:
    """One column per signal: KE against the target's (after the first ten native steps), field
    RMSE over time, and executed against generating actions, both planners with 95% bands."""
    plt = _plt()
    fig, axes = plt.subplots(3, len(signals), figsize=(5 * len(signals), 9), squeeze=False)
    for j, sig in enumerate(signals):
        target = NS2D.make_plant().target(sig)
        t = np.arange(target.fields.shape[0]) * NS2D.dt
        skip = NS2D.skip_frames
        axes[0, j].plot(t[skip:], NS2D.observable("ke")(target.fields)[skip:], "k--", label="target")
        axes[2, j].plot(t[1:], target.actions, "k--", label="generating")
        for i, c in enumerate(planners):
            r = by[(sig, c)]
            band(axes[0, j], t[skip:], _episodes(r, "kinetic_energy")[:, skip:], c, f"C{i}")
            band(axes[1, j], t, _episodes(r, "field_rmse"), c, f"C{i}")
            band(axes[2, j], t[1:], _episodes(r, "actions"), c, f"C{i}")
        axes[0, j].set(title=f"target {sig}", ylabel="kinetic energy")
        axes[1, j].set(ylabel="field RMSE")
        axes[2, j].set(xlabel="t", ylabel="lid speed", ylim=(-0.1, 4.1))
        for ax in axes[:, j]:
            ax.legend(fontsize=7)
    return _save(fig, path)


def reconstruction(res: dict, path: Path, frames=(25, 75, 125, 199)) -> Path:
    """Target A's fields beside the oracle's (its generating schedule) and the JEPA planner's
    (its recorded actions re-simulated), seed 0: speed with velocity arrows."""
    from pdejepa.reproduce.resimulate import resimulate

    plt = _plt()
    seed = res["episodes"][0]["seed"]
    jepa = resimulate(res, [seed]).fields[0]
    target = NS2D.make_plant().target(res["target"])
    oracle = resimulate({**res, "episodes": [{"seed": seed, "actions": target.actions.tolist()}]}).fields[0]
    target = target.fields
    rows = (("target", target), ("oracle (generating actions)", oracle), (f"JEPA {res['controller']}", jepa))
    fig, axes = plt.subplots(3, len(frames), figsize=(3.2 * len(frames), 9.2), squeeze=False)
    fig.suptitle(f"target {res['target']}, seed {seed}: speed (colour, interior scale) and velocity")
    # colours and arrows scaled to the interior (the lid row moves far faster than the flow it drives)
    vmax = max(float(np.linalg.norm(f[list(frames), :-1], axis=-1).max()) for _, f in rows)
    yy, xx = np.mgrid[0:target.shape[1], 0:target.shape[2]]
    for i, (name, f) in enumerate(rows):
        for j, k in enumerate(frames):
            u = f[k]
            ax = axes[i, j]
            ax.imshow(np.linalg.norm(u, axis=-1), origin="lower", vmin=0, vmax=vmax, cmap="viridis")
            ax.quiver(xx[:-1:2, ::2], yy[:-1:2, ::2], u[:-1:2, ::2, 0], u[:-1:2, ::2, 1], color="w",
                      scale=vmax * 12, width=0.006)
            ax.set(xticks=[], yticks=[])
            if i == 0:
                ax.set_title(f"t = {k * NS2D.dt:.3f}")
            if j == 0:
                ax.set_ylabel(name)
    return _save(fig, path)


def regulation(ke: dict, constant: dict, setpoint: float, path: Path) -> Path:
    """KE towards k* and the action (KE-probe regulation), the constant-2.0 reference beside."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    t = np.arange(len(ke["episodes"][0]["kinetic_energy"])) * NS2D.dt
    band(a, t, _episodes(ke, "kinetic_energy"), "KE-probe MPPI", "C3")
    band(a, t, _episodes(constant, "kinetic_energy"), "constant 2.0", "C7")
    a.axhline(setpoint, color="k", ls="--", label=f"k* = {setpoint:.3f}")
    a.set(xlabel="t", ylabel="kinetic energy")
    a.legend(fontsize=8)
    band(b, t[1:], _episodes(ke, "actions"), "KE-probe MPPI", "C3")
    b.axhline(2.5, color="k", ls="--", label="equilibrium 2.5")
    b.set(xlabel="t", ylabel="lid speed", ylim=(-0.1, 4.1))
    b.legend(fontsize=8)
    return _save(fig, path)


def corruption(field_rows: dict, ke_rows: dict, path: Path) -> Path:
    """Bars per measurement condition: fixed-field steady RMSE and KE relative error."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    labels = [k if k == "clean" else f"{k} {p}%" for k, p in field_rows]
    for ax, rows, name in ((axes[0], field_rows, "fixed-field steady RMSE"), (axes[1], ke_rows, "KE relative error (%)")):
        vals = list(rows.values())
        ax.bar(range(len(vals)), [v.mean() for v in vals], yerr=[_ci(v) for v in vals], capsize=3,
               color=["C2"] + ["C1"] * (len(vals) - 1))
        ax.set_xticks(range(len(vals)), labels, rotation=30, fontsize=8)
        ax.set(ylabel=name)
    return _save(fig, path)
