"""The paper's artifacts, in its order: for each section the evaluations it needs (``plan``) and,
from their results, its tables, figures and rows beside the paper's numbers (``build``).

Every interval is a 95% Student's t interval over episodes; paired comparisons are on matched
seeds (:mod:`pdejepa.stats`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdejepa.corruption import Corruption
from pdejepa.eval.evaluation import Evaluation
from pdejepa.eval.optimal import OptimalConfig
from pdejepa.plan.costs import OPERATING_POINTS, adjust_point
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.problems import get_problem
from pdejepa.reproduce import figures, paper
from pdejepa.stats import paired, t_interval

NS2D = get_problem("ns2d")
STEADY = 50  # regulation metrics average the last 50 native steps (the paper's)


def make_target(spec: str):
    """linear, A, B, C or constant:X, made by the cavity's plant."""
    return NS2D.make_plant().target(spec)


@dataclass(frozen=True)
class Settings:
    """What a reproduction runs: the checkpoint, the RL policies' directory, the corpus (the
    audit's training traces) and the scale (``quick``: 2 seeds, 64 candidates, short optimiser)."""

    checkpoint: str
    policies: Path
    data: Path | None
    quick: bool = False
    precision: str = "auto"

    def seeds(self, n: int) -> tuple[int, ...]:
        return tuple(range(2 if self.quick else n))

    @property
    def mppi(self) -> MPPIConfig:
        return MPPIConfig(n_samples=64 if self.quick else MPPIConfig.n_samples)

    @property
    def betas(self) -> tuple[float, ...]:
        return (0.25, 1, 100) if self.quick else (0.25, 0.5, 1, 2, 5, 10, 25, 50, 100, 200)

    @property
    def corruptions(self) -> tuple[tuple[str, int], ...]:
        if self.quick:
            return (("noise", 15), ("missing", 25))
        return tuple(("noise", p) for p in (5, 10, 15)) + tuple(("missing", p) for p in (5, 15, 25))

    def evaluation(self, controller: str, seeds: tuple[int, ...], target: str = "linear", **kw) -> Evaluation:
        """An evaluation of the cavity under these settings (``point`` defaults to the named one)."""
        kw.setdefault("point", OPERATING_POINTS.get(controller))
        kw.setdefault("checkpoint", self.checkpoint if kw["point"] is not None else None)
        optimal = OptimalConfig(iterations=3) if self.quick else OptimalConfig()
        true_mppi = controller == "true-mppi"
        mppi = MPPIConfig(n_samples=16) if (true_mppi and self.quick) else self.mppi
        return Evaluation(controller=controller, target=make_target(target), seeds=seeds, mppi=mppi,
                          precision=self.precision, optimal=optimal, **kw)


@dataclass
class Row:
    """One number the paper reports, beside ours."""

    section: str
    quantity: str
    paper: float
    ours: float | None
    higher_is_better: bool | None

    @property
    def at_least_as_good(self) -> bool | None:
        if self.ours is None or self.higher_is_better is None:
            return None
        return self.ours >= self.paper if self.higher_is_better else self.ours <= self.paper


@dataclass
class Section:
    key: str
    title: str
    lines: list[str] = field(default_factory=list)  # Markdown
    figures: list[str] = field(default_factory=list)  # paths relative to the report
    rows: list[Row] = field(default_factory=list)


# ---------------------------------------------------------------------------- helpers
def values(res: dict, key: str) -> np.ndarray:
    return np.array([e[key] for e in res["episodes"]], dtype=np.float64)


def fmt(x: np.ndarray | None, digits: int = 3) -> str:
    """mean ± t half-width (the half-width left out for one episode; — for no values)."""
    if x is None:
        return "—"
    m, ci = t_interval(x)
    return f"{m:.{digits}f}" if ci is None else f"{m:.{digits}f} ± {ci:.{digits}f}"


def mean(x) -> float:
    return float(np.mean(x))


def table(head: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in body]


def ke_relative_error(res: dict, setpoint: float) -> np.ndarray:
    """Per episode: mean |KE - k*| / k* over the last 50 native frames, in %."""
    ke = np.array([e["kinetic_energy"] for e in res["episodes"]])[:, -STEADY:]
    return 100 * np.mean(np.abs(ke - setpoint) / setpoint, axis=1)


def steady_action(res: dict) -> np.ndarray:
    return np.array([e["actions"] for e in res["episodes"]])[:, -STEADY:].mean(axis=1)


def steady_field_rmse(res: dict) -> np.ndarray | None:
    """Per episode: the field RMSE to the target's final field over the last 50 native steps, as
    a fixed-goal evaluation records it (None for a run without a fixed goal)."""
    return values(res, "steady_field_rmse") if "steady_field_rmse" in res["episodes"][0] else None


def paired_line(a: dict, b: dict, key: str, higher: bool, label: str, digits: int = 3,
                names: tuple[str, str] = ("KE", "latent")) -> str:
    """A - B on the seeds both ran (``names``: what A and B are)."""
    ea, eb = ({e["seed"]: e[key] for e in r["episodes"]} for r in (a, b))
    seeds = sorted(set(ea) & set(eb))
    p = paired([ea[s] for s in seeds], [eb[s] for s in seeds], higher)
    ci = "" if p.ci95 is None else f" ± {p.ci95:.{digits}f}"
    pv = "n/a" if p.p_value is None else f"{p.p_value:.2g}"
    return (f"- {label}: {p.mean:+.{digits}f}{ci} (95% t CI, paired, {p.n} episodes), paired t test p = {pv}; "
            f"{names[0]} better in {p.a_wins}, {names[1]} in {p.b_wins}, ties {p.ties}")


# ---------------------------------------------------------------------------- 1. training
def plan_training(s: Settings) -> list:
    return []


def build_training(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa.model.world_model import resolve_checkpoint
    from pdejepa.train.plots import plot_masks, plot_training, read_metrics

    sec = Section("training", "1. Training curves and the masking protocol")
    ckpt = resolve_checkpoint(s.checkpoint)
    logs = [d for d in (ckpt, ckpt.parent) if (d / "metrics.jsonl").is_file()]
    if logs:
        plot_training(logs[0], str(fig_dir / "training.png"))
        recs = read_metrics(logs[0])
        val = [r for r in recs if "val/roll" in r]
        sec.figures.append("figures/training.png")
        last = val[-1] if val else {}
        sec.lines += table(["logged steps", "last val rollout loss", "last val effective rank", "last val latent std"],
                           [[str(recs[-1]["step"]), f"{last.get('val/roll', float('nan')):.4f}",
                             f"{last.get('val/effective_rank', float('nan')):.1f}",
                             f"{last.get('val/latent_std', float('nan')):.3f}"]])
        sec.lines.append(f"\nFrom `{logs[0] / 'metrics.jsonl'}`.")
    else:
        sec.lines.append(f"No training log (metrics.jsonl) beside {ckpt}: the curves cannot be drawn.")
    plot_masks(fig_dir / "masks.png")
    sec.figures.append("figures/masks.png")
    return sec


# ---------------------------------------------------------------------------- 2. linear table
TEN = ("replay", "constant-2.5", "latent-tracking", "ke-tracking")
FIFTY = ("latent-reward", "ke-reward")


def plan_linear(s: Settings) -> list:
    out = [("optimal-50", s.evaluation("optimal", s.seeds(50)))]
    for c in TEN:
        out.append((f"{c}-10", s.evaluation(c, s.seeds(10), optimum="optimal-50")))
    for c in FIFTY:
        out.append((f"{c}-50", s.evaluation(c, s.seeds(50), optimum="optimal-50")))
    return out


def build_linear(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("linear", "2. Clean linear-reference table")
    body = []
    for name, (label, p_reward, p_ci, p_late) in paper.LINEAR.items():
        r = runs[name]
        body.append([label, str(len(r["episodes"])), fmt(values(r, "native_reward")), f"{p_reward:.3f} ± {p_ci:.3f}",
                     fmt(values(r, "late_field_rmse"), 5), f"{p_late:.5f}", fmt(regret(r, runs["optimal-50"]))])
        sec.rows.append(Row("linear", f"{label}: reward", p_reward, mean(values(r, "native_reward")), True))
        sec.rows.append(Row("linear", f"{label}: late field RMSE", p_late, mean(values(r, "late_field_rmse")), False))
    sec.lines += table(["controller", "episodes", "reward (ours)", "reward (paper)", "late field RMSE (ours)",
                        "late field RMSE (paper)", "regret to the optimum (ours)"], body)
    ke, lat = runs["ke-reward-50"], runs["latent-reward-50"]
    sec.lines += ["", "Paired, KE (1, 0.05) − latent (0.05, 0.05), on the same seeds:",
                  paired_line(ke, lat, "native_reward", True, "reward"),
                  paired_line(ke, lat, "late_field_rmse", False, "late field RMSE", 5),
                  f"- paper: reward +{paper.LINEAR_PAIRED['reward']} ± {paper.LINEAR_PAIRED['reward_ci95']}, "
                  f"higher in {paper.LINEAR_PAIRED['reward_wins']} of 50, late RMSE lower in "
                  f"{paper.LINEAR_PAIRED['late_rmse_wins']} of 50"]
    d = values(ke, "native_reward") - values(lat, "native_reward")
    sec.rows.append(Row("linear", "paired reward KE − latent (50 episodes)", paper.LINEAR_PAIRED["reward"],
                        mean(d), True))
    return sec


def regret(res: dict, optimum: dict) -> np.ndarray:
    best = {e["seed"]: e["native_reward"] for e in optimum["episodes"]}
    return np.array([best[e["seed"]] - e["native_reward"] for e in res["episodes"]])


# ---------------------------------------------------------------------------- 3. frontier
def _beta_name(beta: float) -> str:
    return f"frontier/ke-{beta:g}"


def plan_frontier(s: Settings) -> list:
    ke = OPERATING_POINTS["ke-tracking"]
    out = [(_beta_name(b), s.evaluation("ke-tracking", s.seeds(10), point=adjust_point(ke, f"ke:{b:g} + action:0.05")))
           for b in s.betas]
    out.append(("latent-reward-10", s.evaluation("latent-reward", s.seeds(10))))
    return out


def build_frontier(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("frontier", "3. The cost-scale frontier (KE planning, λ_a = 0.05, ten matched episodes)")
    lat = runs["latent-reward-10"]
    per_beta = {b: runs[_beta_name(b)] for b in s.betas}
    figures.frontier(per_beta, lat, fig_dir / "frontier.png")
    sec.figures.append("figures/frontier.png")
    body = [[f"KE (β = {b:g}, 0.05)", fmt(values(r, "native_reward")), fmt(values(r, "late_field_rmse"), 5)]
            for b, r in per_beta.items()]
    body.append(["latent-L2 (0.05, 0.05)", fmt(values(lat, "native_reward")), fmt(values(lat, "late_field_rmse"), 5)])
    sec.lines += table(["planner", "reward", "late field RMSE"], body)
    f = paper.FRONTIER
    if 1 in per_beta:
        sec.rows += [Row("frontier", "KE β = 1: reward", f["ke_reward_beta1"], mean(values(per_beta[1], "native_reward")), True),
                     Row("frontier", "KE β = 1: late field RMSE", f["ke_late_rmse_beta1"],
                         mean(values(per_beta[1], "late_field_rmse")), False)]
    if 100 in per_beta:
        sec.rows.append(Row("frontier", "KE β = 100: late field RMSE", f["ke_late_rmse_beta100"],
                            mean(values(per_beta[100], "late_field_rmse")), False))
    sec.rows += [Row("frontier", "latent (0.05, 0.05): reward", f["latent_reward"], mean(values(lat, "native_reward")), True),
                 Row("frontier", "latent (0.05, 0.05): late field RMSE", f["latent_late_rmse"],
                     mean(values(lat, "late_field_rmse")), False)]
    return sec


# ---------------------------------------------------------------------------- 4. native reward
NATIVE = ("optimal", "true-mppi", "constant-2.5", "ke-reward", "latent-reward", "ppo", "sac")
NATIVE_LABELS = {"optimal": "optimal control (differentiable simulator; the Gym's: model-based optimisation)", "true-mppi": "true-model MPPI",
                 "constant-2.5": "constant 2.5", "ke-reward": "JEPA KE-probe MPPI (1, 0.05)",
                 "latent-reward": "JEPA latent-L2 MPPI (0.05, 0.05)", "ppo": "PPO (stable-baselines3, ours)",
                 "sac": "SAC (stable-baselines3, ours)"}
TRUE_MPPI_SEEDS = 10  # true-model MPPI simulates every candidate: ten episodes per protocol


def _native_name(c: str, initial: str) -> str:
    if initial == "gym-seeded" and c in ("optimal", "ke-reward", "latent-reward"):
        return f"{c}-50"  # the linear table's runs
    n = TRUE_MPPI_SEEDS if c == "true-mppi" else 50
    return f"native/{c}-{initial}-{n}"


def plan_native(s: Settings) -> list:
    out = []
    for initial in ("gym-seeded", "zero"):
        zero = initial == "zero"
        for c in NATIVE:
            seeds = s.seeds(TRUE_MPPI_SEEDS if c == "true-mppi" else 50)
            kw = dict(zero_initial=zero)
            if c in ("ppo", "sac"):
                kw["checkpoint"] = str(s.policies / f"{c}-{initial}")
            if c != "optimal":
                kw["optimum"] = _native_name("optimal", initial)
            if c == "optimal" and initial == "gym-seeded":
                continue  # the linear table's
            out.append((_native_name(c, initial), s.evaluation(c, seeds, **kw)))
    return out


def build_native(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa import files
    from pdejepa.eval.rl import META

    sec = Section("native", "4. Native-reward comparison under both protocols")
    body = []
    for c in NATIVE:
        row = [NATIVE_LABELS[c]]
        for initial in ("gym-seeded", "zero"):
            r = runs[_native_name(c, initial)]
            row += [f"{fmt(values(r, 'native_reward'))} ({len(r['episodes'])})"]
        pub = paper.PUBLISHED_NATIVE.get(c)
        row.append("" if pub is None else f"{pub:.3f}")
        row.append("" if c not in paper.PAPER_NATIVE else f"{paper.PAPER_NATIVE[c]:.3f}")
        body.append(row)
        if pub is not None:
            sec.rows.append(Row("native", f"{NATIVE_LABELS[c]}, zero initial state, vs the Gym's published", pub,
                                mean(values(runs[_native_name(c, 'zero')], "native_reward")), True))
        if c in paper.PAPER_NATIVE:
            sec.rows.append(Row("native", f"{NATIVE_LABELS[c]}, 50 seeded episodes", paper.PAPER_NATIVE[c],
                                mean(values(runs[_native_name(c, 'gym-seeded')], "native_reward")), True))
    sec.lines += table(["controller", "reward, Gym-seeded states (episodes)", "reward, zero state (episodes)",
                        "PDE Control Gym published (zero state)", "paper (seeded)"], body)
    notes = []
    for c in ("ppo", "sac"):
        for initial in ("gym-seeded", "zero"):
            m = files.read_json(s.policies / f"{c}-{initial}" / META)
            notes.append(f"- {c.upper()} ({initial}): {m['timesteps']:,} timesteps, trained in {m['train_seconds']:.0f} s "
                         f"on {m['torch_threads']} thread(s)")
    sec.lines += ["", "Published values: PDE Control Gym's table (PPO, model-based optimisation, SAC), from the "
                  "zero initial state, acting every solver step; they are not our runs. Our PPO and SAC act every "
                  "native step too; the JEPA planners hold each action for two. Policies:"] + notes
    sec.lines.append(f"- true-model MPPI runs {TRUE_MPPI_SEEDS if not s.quick else 2} episodes per protocol "
                     "(it simulates every candidate)")
    return sec


# ---------------------------------------------------------------------------- 5. aperiodic
SIGNALS = ("A", "B", "C")
PULSE_PLANNERS = ("latent-tracking", "ke-aperiodic")


def plan_aperiodic(s: Settings) -> list:
    return [(f"aperiodic/{sig}-{c}", s.evaluation(c, s.seeds(10), target=sig)) for sig in SIGNALS
            for c in PULSE_PLANNERS]


def build_aperiodic(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa.data.audit import audit

    sec = Section("aperiodic", "5. Aperiodic targets")
    if s.data is not None:  # the planner never sees the corpus: only the audit reads it
        a = audit(s.data, "A", out_dir=fig_dir)
        sec.figures.append("figures/audit_A.png")
        sec.lines.append(f"Action-space audit: pulse A's nearest of {a['n_train_traces']} training traces lies at action "
                         f"RMSE {a['nn_rmse']:.3f} (paper {paper.AUDIT_A_NEAREST}); the period-0.1 cosine's at "
                         f"{a['cosine_comparator_nn_rmse']:.3f}. Corpus: `{s.data}`.\n")
        sec.rows.append(Row("aperiodic", "pulse A: nearest training trace (action RMSE)", paper.AUDIT_A_NEAREST,
                            a["nn_rmse"], None))
    else:
        sec.lines.append("No corpus given (--data): the action-space audit is left out.\n")
    by = {(sig, c): runs[f"aperiodic/{sig}-{c}"] for sig in SIGNALS for c in PULSE_PLANNERS}
    figures.tracking(by, SIGNALS, PULSE_PLANNERS, fig_dir / "aperiodic_tracking.png")
    sec.figures.append("figures/aperiodic_tracking.png")
    keys = ("native_reward", "late_field_rmse", "final_field_rmse", "late_ke_rmse", "action_total_variation")
    body = []
    for sig in SIGNALS + ("pooled",):
        for c in PULSE_PLANNERS:
            group = [by[(g, c)] for g in SIGNALS] if sig == "pooled" else [by[(sig, c)]]
            col = {k: np.concatenate([values(r, k) for r in group]) for k in keys}
            p = paper.PULSE[(sig, c)]
            body.append([sig, c] + [f"{fmt(col[k], 5 if k != 'native_reward' else 3)}" for k in keys]
                        + [f"{p[0]:.3f} / {p[1]:.5f} / {p[2]:.5f} / {p[3]:.5f}"])
            for k, pv, higher in zip(keys[:4], p, (True, False, False, False)):
                sec.rows.append(Row("aperiodic", f"{sig} {c}: {k}", pv, mean(col[k]), higher))
    sec.lines += table(["signal", "planner", "reward", "late field RMSE", "final field RMSE", "late KE RMSE",
                        "action TV", "paper: reward / late / final / late KE"], body)
    ke, lat = (pooled(by, c) for c in ("ke-aperiodic", "latent-tracking"))
    sec.lines += ["", "Pooled, KE − latent on matched (signal, seed) episodes:",
                  paired_line(ke, lat, "late_field_rmse", False, "late field RMSE", 5),
                  paired_line(ke, lat, "native_reward", True, "reward")]
    figures.reconstruction(by[("A", "ke-aperiodic")], fig_dir / "reconstruction_A.png")
    sec.figures.append("figures/reconstruction_A.png")
    return sec


def pooled(by: dict, planner: str) -> dict:
    """The planner's episodes of every signal, numbered alike for both planners (signal, then
    seed), so that pooled episodes pair on (signal, seed)."""
    eps = [e for sig in SIGNALS for e in sorted(by[(sig, planner)]["episodes"], key=lambda e: e["seed"])]
    return {"episodes": [{**e, "seed": i} for i, e in enumerate(eps)]}


# ---------------------------------------------------------------------------- 6. regulation
def plan_regulation(s: Settings) -> list:
    t = NS2D.regulation_target
    return [("regulation/ke-regulate", s.evaluation("ke-regulate", s.seeds(10), target=t)),
            ("regulation/latent-regulate", s.evaluation("latent-regulate", s.seeds(10), target=t)),
            ("regulation/constant-2.0", s.evaluation("constant-2.0", s.seeds(10), target=t))]


def setpoint() -> float:
    return float(NS2D.observable("ke")(make_target(NS2D.regulation_target).fields[-1]))


def build_regulation(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("regulation", "6. Fixed-KE regulation and fixed-field stabilisation")
    k = setpoint()
    ke, lat, const = (runs[f"regulation/{n}"] for n in ("ke-regulate", "latent-regulate", "constant-2.0"))
    figures.regulation(ke, const, k, fig_dir / "regulation.png")
    sec.figures.append("figures/regulation.png")
    body = [[name, fmt(ke_relative_error(r, k), 2), fmt(steady_action(r)), fmt(steady_field_rmse(r), 4)]
            for name, r in (("KE-probe MPPI to k*", ke), ("latent-L2 to the encoded field", lat),
                            ("constant 2.0", const))]
    sec.lines += [f"k* = {k:.4f} (the KE of the field the lid holds at 2.5); last {STEADY} native steps.", ""]
    sec.lines += table(["controller", "KE relative error (%)", "steady action", "steady field RMSE"], body)
    r = paper.REGULATION
    sec.rows += [Row("regulation", "KE regulation: relative error (%)", r["ke_relative_error_pct"],
                     mean(ke_relative_error(ke, k)), False),
                 Row("regulation", "constant 2.0: relative error (%)", r["constant_2.0_relative_error_pct"],
                     mean(ke_relative_error(const, k)), None),
                 Row("regulation", "KE regulation: steady action (equilibrium 2.5)", r["steady_action"],
                     mean(steady_action(ke)), None),
                 Row("regulation", "latent-L2 fixed field: steady field RMSE", r["latent_steady_field_rmse"],
                     mean(steady_field_rmse(lat)), False)]
    return sec


# ---------------------------------------------------------------------------- 7. corruption
def _corrupt_name(c: str, kind: str, pct: int) -> str:
    return f"corruption/{c}-{kind}-{pct}"


def plan_corruption(s: Settings) -> list:
    out = []
    for c in ("latent-regulate", "ke-regulate"):
        for kind, pct in s.corruptions:
            out.append((_corrupt_name(c, kind, pct), s.evaluation(c, s.seeds(10), target=NS2D.regulation_target,
                                                                  corruption=Corruption(**{kind: pct / 100}))))
    return out


def build_corruption(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("corruption", "7. The corruption diagnostic (clean-fitted readouts)")
    k = setpoint()
    cells = [("clean", 0)] + list(s.corruptions)

    def run(c, kind, pct):
        return runs[f"regulation/{c}"] if kind == "clean" else runs[_corrupt_name(c, kind, pct)]

    body, field_rows, ke_rows = [], {}, {}
    for kind, pct in cells:
        lat, ke = run("latent-regulate", kind, pct), run("ke-regulate", kind, pct)
        field_rows[(kind, pct)], ke_rows[(kind, pct)] = steady_field_rmse(lat), ke_relative_error(ke, k)
        body.append([kind if kind == "clean" else f"{kind} {pct}%", fmt(field_rows[(kind, pct)], 4),
                     fmt(ke_rows[(kind, pct)], 1), fmt(steady_action(ke))])
    figures.corruption(field_rows, ke_rows, fig_dir / "corruption.png")
    sec.figures.append("figures/corruption.png")
    sec.lines += table(["measurement", "fixed-field steady RMSE (latent-L2)", "KE relative error (%)",
                        "KE steady action"], body)
    c = paper.CORRUPTION
    sec.rows += [Row("corruption", "fixed field, clean: steady RMSE", c["field_clean"], mean(field_rows[("clean", 0)]), False),
                 Row("corruption", "KE, clean: relative error (%)", c["ke_clean_pct"], mean(ke_rows[("clean", 0)]), False)]
    if ("noise", 15) in field_rows:
        sec.rows.append(Row("corruption", "fixed field, 15% noise: steady RMSE", c["field_noise_15"],
                            mean(field_rows[("noise", 15)]), False))
    for kind, key in (("noise", "ke_noise_pct"), ("missing", "ke_missing_pct")):
        got = [mean(v) for (kd, _), v in ke_rows.items() if kd == kind]
        if got:
            sec.rows += [Row("corruption", f"KE, {kind}: smallest relative error over levels (%)", c[key][0], min(got), False),
                         Row("corruption", f"KE, {kind}: largest relative error over levels (%)", c[key][1], max(got), False)]
    return sec


# ---------------------------------------------------------------------------- 8. transport
# The transport PDE's task 1 (issue 12), beside the Gym notebook's numbers, with the committed
# transport model and RL policies (docs/transport_control.md); not a section of the paper.
TRANSPORT = ("backstepping", "constant-0", "ppo", "sac", "true-mppi", "stabilise-field", "stabilise-l2",
             "stabilise-latent")
TRANSPORT_LABELS = {"backstepping": "backstepping (full model)", "constant-0": "zero action",
                    "ppo": "PPO (committed policy)", "sac": "SAC (committed policy)",
                    "true-mppi": "true-model MPPI (exact plant, stabilise-l2's cost)",
                    "stabilise-field": "JEPA decoded-profile MPPI", "stabilise-l2": "JEPA L2-probe MPPI", "stabilise-latent": "JEPA latent MPPI (zero goal)"}
# The refitted predictor at the settings that meet task 1's goal (chosen on seeds 100..149;
# docs/transport_control.md, "The delay in the cost"): H 10 latent steps, the decoded profile scored
# from the 4th on, ten MPPI iterations at each episode's cold first plan.
REFIT = ("transport-cpu-refit", dict(cost="field:10@4-10 + effort:1", temperature=100.0, sigma=1.5, horizon=10,
                                     first_iterations=10))
REFIT_LABEL = "JEPA decoded-profile MPPI, refitted predictor, the delay in the cost (H 10)"


def plan_transport(s: Settings) -> list:
    from pdejepa.eval.quickstart import CHECKPOINTS
    from pdejepa.eval.registry import exact_point
    from pdejepa.plan.costs import POINTS

    problem = get_problem("transport1d")
    target = problem.make_plant().target("zero")
    out = []
    for c in TRANSPORT:
        point = POINTS[problem.name].get(c)
        ckpt = {"ppo": "transport-ppo", "sac": "transport-sac"}.get(c, "transport-cpu" if point else None)
        if c == "true-mppi":
            point = exact_point(problem.name)
        if point is not None and s.quick:
            point = adjust_point(point, samples=s.mppi.n_samples)
        out.append((f"transport/{c}", Evaluation(
            controller=c, target=target, seeds=s.seeds(50), problem=problem.name, point=point,
            checkpoint=None if ckpt is None else str(CHECKPOINTS / ckpt), mppi=s.mppi, precision=s.precision)))
    ckpt, settings = REFIT
    point = adjust_point(POINTS[problem.name]["stabilise-field"], **settings,
                         samples=s.mppi.n_samples if s.quick else None)
    out.append(("transport/stabilise-field-refit", Evaluation(
        controller="stabilise-field", target=target, seeds=s.seeds(50), problem=problem.name, point=point,
        checkpoint=str(CHECKPOINTS / ckpt), mppi=s.mppi, precision=s.precision)))
    return out


def build_transport(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa.envs.transport_plant import TransportPlant

    sec = Section("transport", "8. The transport PDE (not in the paper): the Gym's stabilisation task")
    published = TransportPlant.published_returns
    body = []
    for c in TRANSPORT:
        r = runs[f"transport/{c}"]
        pub = published.get(c)
        body.append([TRANSPORT_LABELS[c], f"{fmt(values(r, 'native_reward'), 2)} ({len(r['episodes'])})",
                     "" if pub is None else f"{pub:.2f}", fmt(values(r, "final_l2"), 2)])
    refit = runs["transport/stabilise-field-refit"]
    body.append([REFIT_LABEL, f"{fmt(values(refit, 'native_reward'), 2)} ({len(refit['episodes'])})", "",
                 fmt(values(refit, "final_l2"), 2)])
    sec.lines += table(["controller", "reward (episodes)", "Gym notebook", "final ‖u‖"], body)
    jepa = runs["transport/stabilise-field"]  # the interface that stabilises (docs/transport_control.md)
    sec.lines.append("")
    for run, name in ((jepa, "JEPA decoded-profile MPPI"), (refit, "JEPA refitted, delay in the cost")):
        sec.lines += [paired_line(run, runs["transport/ppo"], "native_reward", True, f"{name} − PPO, reward", 2,
                                  ("JEPA", "PPO")),
                      paired_line(run, runs["transport/backstepping"], "native_reward", True,
                                  f"{name} − backstepping, reward", 2, ("JEPA", "backstepping"))]
    sec.lines += ["", f"Gym notebook: {TransportPlant.published_source}; its PPO and SAC are its own policies."]
    return sec


SECTIONS = {
    "training": (plan_training, build_training),
    "linear": (plan_linear, build_linear),
    "frontier": (plan_frontier, build_frontier),
    "native": (plan_native, build_native),
    "aperiodic": (plan_aperiodic, build_aperiodic),
    "regulation": (plan_regulation, build_regulation),
    "corruption": (plan_corruption, build_corruption),
    "transport": (plan_transport, build_transport),
}
