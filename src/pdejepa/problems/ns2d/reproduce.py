"""The paper's sections of ``pdejepa reproduce``, in its order: for each the evaluations it needs
(``plan``) and, from their results, its tables, figures and rows beside the paper's numbers
(``build``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdejepa.corruption import Corruption
from pdejepa.eval.evaluation import Evaluation
from pdejepa.plan.operating_point import adjust_point, fast_sampler, operating_points
from pdejepa.problems.ns2d import NS2D, figures, paper
from pdejepa.reproduce.report import Row, Section, Settings, fmt, mean, paired_line, table, values

OPERATING_POINTS = operating_points(NS2D)
STEADY = 50  # regulation metrics average the last 50 native steps (the paper's)


def make_target(spec: str):
    """linear, A, B, C or constant:X, made by the cavity's plant."""
    return NS2D.make_plant().target(spec)


def betas(s: Settings) -> tuple[float, ...]:
    return (0.25, 1, 100) if s.quick else (0.25, 0.5, 1, 2, 5, 10, 25, 50, 100, 200)


def corruptions(s: Settings) -> tuple[tuple[str, int], ...]:
    if s.quick:
        return (("noise", 15), ("missing", 25))
    return tuple(("noise", p) for p in (5, 10, 15)) + tuple(("missing", p) for p in (5, 15, 25))


def evaluation(s: Settings, controller: str, seeds: tuple[int, ...], target: str = "linear", **kw) -> Evaluation:
    """An evaluation of the cavity under these settings (``point`` defaults to the named one)."""
    kw.setdefault("point", OPERATING_POINTS.get(controller))
    kw.setdefault("checkpoint", s.checkpoint if kw["point"] is not None else None)
    mppi = s.true_mppi if controller == "true-mppi" else s.mppi
    return Evaluation(controller=controller, target=make_target(target), seeds=seeds, mppi=mppi,
                      precision=s.precision, optimal_iterations=s.optimal_iterations, **kw)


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


# ---------------------------------------------------------------------------- 2. linear table
TEN = ("replay", "constant-2.5", "latent-tracking", "ke-tracking")
FIFTY = ("latent-reward", "ke-reward")


def plan_linear(s: Settings) -> list:
    out = [("optimal-50", evaluation(s, "optimal", s.seeds(50)))]
    for c in TEN:
        out.append((f"{c}-10", evaluation(s, c, s.seeds(10), optimum="optimal-50")))
    for c in FIFTY:
        out.append((f"{c}-50", evaluation(s, c, s.seeds(50), optimum="optimal-50")))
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
    out = [(_beta_name(b), evaluation(s, "ke-tracking", s.seeds(10), point=adjust_point(ke, f"ke:{b:g} + action:0.05")))
           for b in betas(s)]
    out.append(("latent-reward-10", evaluation(s, "latent-reward", s.seeds(10))))
    return out


def build_frontier(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("frontier", "3. The cost-scale frontier (KE planning, λ_a = 0.05, matched episodes)")
    lat = runs["latent-reward-10"]
    per_beta = {b: runs[_beta_name(b)] for b in betas(s)}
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
            out.append((_native_name(c, initial), evaluation(s, c, seeds, **kw)))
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
    return [(f"aperiodic/{sig}-{c}", evaluation(s, c, s.seeds(10), target=sig)) for sig in SIGNALS
            for c in PULSE_PLANNERS]


def build_aperiodic(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa.problems.ns2d.audit import audit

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
    return [("regulation/ke-regulate", evaluation(s, "ke-regulate", s.seeds(10), target=t)),
            ("regulation/latent-regulate", evaluation(s, "latent-regulate", s.seeds(10), target=t)),
            ("regulation/constant-2.0", evaluation(s, "constant-2.0", s.seeds(10), target=t))]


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
        for kind, pct in corruptions(s):
            out.append((_corrupt_name(c, kind, pct), evaluation(s, c, s.seeds(10), target=NS2D.regulation_target,
                                                                  corruption=Corruption(**{kind: pct / 100}))))
    return out


def build_corruption(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("corruption", "7. The corruption diagnostic (clean-fitted readouts)")
    k = setpoint()
    cells = [("clean", 0)] + list(corruptions(s))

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


PLANNED = ("latent-tracking", "ke-tracking")  # the quickstart's latent rows


def plan_planners(s: Settings) -> list:
    out = []
    for c in PLANNED:  # the paper's sampler: the linear section's runs
        out.append((f"{c}-10", evaluation(s, c, s.seeds(10), optimum="optimal-50")))
        out.append((f"{c}-icem-10", evaluation(s, c, s.seeds(10), point=fast_sampler(OPERATING_POINTS[c]),
                                               optimum="optimal-50")))
    return out


def build_planners(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("planners", "8. The paper's sampler against `--solver icem` (ours; the quickstart's latent rows)")
    body = []
    for c in PLANNED:
        for name in (f"{c}-10", f"{c}-icem-10"):
            r = runs[name]
            sv = r["solver"]  # the settings the run planned with
            sampler = (f"icem, {sv['n_samples']} + {sv['elites']} elites × {sv['iterations']}, "
                       f"{sv['refine_steps']} {sv['refine']} step{'s' * (sv['refine_steps'] != 1)}" if name.endswith("-icem-10")
                       else f"paper's MPPI, {sv['n_samples']} × {sv['iterations']}")
            body.append([c, sampler, str(len(r["episodes"])), fmt(values(r, "native_reward")),
                         fmt(values(r, "late_field_rmse"), 5), f"{r['summary']['plan_ms_per_episode_step']:.1f}"])
    sec.lines += table(["point", "sampler", "episodes", "reward", "late field RMSE", "ms per episode-step"], body)
    sec.lines += ["", "Paired, icem − the paper's sampler, on the same seeds:"]
    for c in PLANNED:
        a, b = runs[f"{c}-icem-10"], runs[f"{c}-10"]
        sec.lines += [paired_line(a, b, "native_reward", True, f"{c} reward", names=("icem", "MPPI")),
                      paired_line(a, b, "late_field_rmse", False, f"{c} late field RMSE", 5, names=("icem", "MPPI"))]
    return sec


SECTIONS = {
    "linear": (plan_linear, build_linear),
    "frontier": (plan_frontier, build_frontier),
    "native": (plan_native, build_native),
    "aperiodic": (plan_aperiodic, build_aperiodic),
    "regulation": (plan_regulation, build_regulation),
    "corruption": (plan_corruption, build_corruption),
    "planners": (plan_planners, build_planners),
}
