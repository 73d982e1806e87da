"""`pdejepa reproduce`: the statistics against textbook values, the quick reproduction end to
end on the tiny checkpoint (every section, table and figure), resuming, and every results.json
it writes re-simulating exactly from its recorded actions."""

import csv
import dataclasses
import json
from pathlib import Path
import re

import numpy as np
import pytest

from pdejepa import metrics
from pdejepa.cli import main
from pdejepa.problem import get_problem
from pdejepa.reproduce.resimulate import resimulate
from pdejepa.reproduce.sections import SECTIONS
from pdejepa.stats import paired, t_interval

# Student's sleep data (Cushny & Peebles; R's `sleep`): extra hours of sleep under two drugs,
# the same ten patients. R: t.test(extra ~ group, paired = TRUE): t = -4.0621, df = 9,
# p-value = 0.002833, 95% CI (-2.4598858, -0.7001142), mean difference -1.58.
DRUG1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
DRUG2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


def test_t_interval_is_students_not_the_normal_approximation():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    mean, half = t_interval(x)
    assert mean == 5.5
    assert half == pytest.approx(2.262157163 * x.std(ddof=1) / np.sqrt(10), rel=1e-9)  # t_{0.975, 9}
    assert half > 1.96 * x.std(ddof=1) / np.sqrt(10) * 1.13  # the normal one is ~13% too narrow at n = 10
    assert t_interval([3.0]) == (3.0, None)


def test_paired_comparison_matches_the_textbook_sleep_data():
    p = paired(DRUG1, DRUG2, higher_is_better=True)
    assert p.n == 10 and p.mean == pytest.approx(-1.58)
    assert p.mean - p.ci95 == pytest.approx(-2.4598858, abs=1e-7)
    assert p.mean + p.ci95 == pytest.approx(-0.7001142, abs=1e-7)
    assert p.p_value == pytest.approx(0.002833, abs=1e-6)
    assert (p.a_wins, p.b_wins, p.ties) == (0, 9, 1)
    assert paired(DRUG1, DRUG2, higher_is_better=False).a_wins == 9


@pytest.fixture(scope="module")
def quick(tiny_checkpoint, tiny_corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "quick"
    args = ["reproduce", "--quick", "--threads", "1", "--checkpoint", str(tiny_checkpoint), "--data",
            str(tiny_corpus), "--out", str(out)]
    assert main(args) == 0
    return out, args


def test_quick_reproduction_writes_every_section_table_and_figure(quick):
    out, _ = quick
    text = (out / "REPORT.md").read_text()
    for n, title in enumerate(["Training curves", "Clean linear-reference table", "cost-scale frontier",
                               "Native-reward comparison", "Aperiodic targets", "Fixed-KE regulation",
                               "corruption diagnostic", "sampler against `--solver icem`", "The transport PDE",
                               "The reaction-diffusion PDE", "Side by side"], start=1):
        assert f"## {n}. " in text and title in text, title
    for fig in ("training", "masks", "frontier", "audit_A", "aperiodic_tracking", "reconstruction_A",
                "regulation", "corruption"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 1000, fig
        assert f"(figures/{fig}.png)" in text, fig
    for head in ("| controller | episodes | reward (ours) | reward (paper)", "| planner | reward | late field RMSE",
                 "| controller | reward, Gym-seeded states", "| signal | planner | reward",
                 "| controller | KE relative error (%)", "| measurement | fixed-field steady RMSE",
                 "| controller | reward (episodes) | Gym notebook", "| section | quantity | paper | ours",
                 "| point | sampler | episodes | reward | late field RMSE | ms per episode-step |"):
        assert head in text, head
    assert "machine:" in text and "torch 2." in text and "checkpoint:" in text and "## Runs" in text
    rows = list(csv.DictReader((out / "paper_vs_ours.csv").open()))
    assert {r["section"] for r in rows} == set(SECTIONS) - {"training", "transport", "planners",
                                                             "reaction_diffusion"}  # not the paper's
    for r in rows:  # ours − paper is what it says
        if r["ours"]:
            assert float(r["ours_minus_paper"]) == pytest.approx(float(r["ours"]) - float(r["paper"]))
    # PPO and SAC were trained here (the quick budget) and evaluated under both protocols
    for c in ("ppo", "sac"):
        for initial in ("zero", "gym-seeded"):
            res = json.loads((out / "runs" / "native" / f"{c}-{initial}-50" / "results.json").read_text())
            assert res["controller"] == c and res["initial"] == initial
    for c in ("backstepping", "ppo", "stabilise-field", "stabilise-l2"):  # the transport section's, with the committed models
        res = json.loads((out / "runs" / "transport" / c / "results.json").read_text())
        assert res["problem"] == "transport1d" and res["controller"] == c and len(res["episodes"]) == 2
    assert "JEPA decoded-profile MPPI − PPO, reward" in text
    refit = json.loads((out / "runs" / "transport" / "stabilise-field-refit" / "results.json").read_text())
    assert refit["checkpoint"].endswith("transport-cpu-refit") and len(refit["episodes"]) == 2
    assert {k: refit["operating_point"][k] for k in ("cost", "horizon", "first_iterations", "temperature")} == \
        {"cost": "field:10@4-10 + effort:1", "horizon": 10, "first_iterations": 10, "temperature": 100.0}
    assert "JEPA refitted, delay in the cost − backstepping, reward" in text
    replay = json.loads((out / "runs" / "replay-10" / "results.json").read_text())
    assert replay["summary"]["regret_to_optimum"]["mean"] is not None  # scored against the stored optimum


def test_a_second_invocation_reuses_every_run_and_another_configuration_reruns(quick, capsys, tmp_path_factory):
    out, args = quick
    before = {p: p.read_bytes() for p in (out / "runs").rglob("results.json")}
    capsys.readouterr()
    assert main(args) == 0
    assert "(0 ran now)" in capsys.readouterr().out
    assert {p: p.read_bytes() for p in (out / "runs").rglob("results.json")} == before
    doc = out.parent / "docs" / "results.md"  # a report elsewhere links the figures of DIR from where it is
    doc.parent.mkdir()
    assert main(args + ["--report", str(doc)]) == 0
    assert "(0 ran now)" in capsys.readouterr().out
    links = re.findall(r"!\[[^]]*\]\(([^)]+)\)", doc.read_text())
    assert links and all(link.startswith("../quick/figures/") and (doc.parent / link).is_file() for link in links)
    rerun = next(ln for ln in doc.read_text().splitlines() if ln.startswith("- rerun:"))
    assert f"--out {out} " in rerun and rerun.endswith(f"--report {doc}`")
    assert " --quick" in rerun and f" --data {args[args.index('--data') + 1]}" in rerun and " --threads 1" in rerun  # all that decides results
    assert all(" --threads 1`" in ln for ln in doc.read_text().splitlines() if ln.startswith("Rerun:"))
    assert main(args + ["--report", str(out.parent / "none" / "r.md")]) == 2
    assert "no folder" in capsys.readouterr().err
    notes = out.parent / "notes.md"  # a file that is not a report is never replaced
    notes.write_text("# my notes\n")
    assert main(args + ["--report", str(notes)]) == 2
    assert "is not a pdejepa reproduce report" in capsys.readouterr().err and notes.read_text() == "# my notes\n"
    report = (out / "REPORT.md").read_text()
    full = blocks(report)
    # another precision reruns the runs it decides, but is not merged into a report of the other
    fp32 = args[:-4] + ["--out", str(out), "--only", "regulation", "--precision", "fp32"]
    assert main(fp32) == 2 and "made with other precision auto, not fp32" in capsys.readouterr().err
    assert (out / "REPORT.md").read_text() == report
    # nor written elsewhere from DIR's runs: it would replace the runs, figures and CSV of DIR's report
    stored = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and not p.name.startswith(".")}
    assert main(fp32 + ["--report", str(out.parent / "fp32.md")]) == 2
    err = capsys.readouterr().err
    assert f"--out {out} holds REPORT.md of another reproduction" in err and "made with other precision auto" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and not p.name.startswith(".")} == stored
    assert not (out.parent / "fp32.md").exists()
    assert main(args + ["--only", "regulation"]) == 0
    assert "(0 ran now)" in capsys.readouterr().out
    # --only rewrites its own section of the report it replaces and keeps the others', with their runs
    part = blocks((out / "REPORT.md").read_text())
    assert list(part) == list(full)
    assert {k: v for k, v in part.items() if k not in ("head", "6", "11", "Runs")} == \
        {k: v for k, v in full.items() if k not in ("head", "6", "11", "Runs")}
    assert "this invocation ran regulation (`--only`)" in part["head"]
    runs = dict(re.findall(r"(?m)^\| (\S+) \| \d+ \| \d+ \| (\w+) \|", part["Runs"]))
    assert set(runs) == set(re.findall(r"(?m)^\| (\S+) \| \d+ \|", full["Runs"]))
    assert {n for n, how in runs.items() if how != "kept"} == {"regulation/ke-regulate", "regulation/latent-regulate",
                                                                "regulation/constant-2.0"}
    assert main(args + ["--only", "reaction_diffusion"]) == 0  # a section with no number of the paper
    assert "(0 ran now)" in capsys.readouterr().out
    text = (out / "REPORT.md").read_text()
    assert "## 10. The reaction-diffusion PDE" in text and "## 11. Side by side" in text
    assert "| code |" in text and "| this |" in text and "other code" not in text  # every run this code's
    alone = tmp_path_factory.mktemp("alone") / "r.md"  # a new report of one section holds that section alone
    assert main(args + ["--only", "reaction_diffusion", "--report", str(alone)]) == 0
    assert list(blocks(alone.read_text())) == ["head", "10", "Runs"]
    # the folder spelled relative to here, absolute in its report: the same folder
    import os
    import shutil

    moved = out.parent / "moved"
    shutil.copytree(out, moved)
    (moved / "REPORT.md").write_text((moved / "REPORT.md").read_text().replace(str(out), str(moved)))
    here = os.getcwd()
    os.chdir(out.parent)
    try:
        relative = [a if a != str(out) else "moved" for a in args]
        assert main(relative + ["--only", "reaction_diffusion"]) == 0, capsys.readouterr().err
    finally:
        os.chdir(here)


def blocks(report: str) -> dict[str, str]:
    """A report's header and sections, by number (or name), each as its text."""
    parts = re.split(r"(?m)^(?=## )", report)
    return {"head": parts[0], **{re.match(r"## (\d+|\w+)", p).group(1): p for p in parts[1:]}}


@pytest.mark.parametrize("run", ["replay-10", "ke-tracking-10", "native/ppo-zero-50", "native/optimal-zero-50",
                                 "corruption/ke-regulate-noise-15", "aperiodic/B-ke-aperiodic"])
def test_every_results_json_re_simulates_exactly(quick, run):
    """Replay the recorded actions through the simulator from the same initial states and
    recompute the reward and the field RMSEs: bit for bit under the recording's thread count
    (one, as the tests run)."""
    out, _ = quick
    res = json.loads((out / "runs" / run / "results.json").read_text())
    ep = resimulate(res)
    target = get_problem("ns2d").make_plant().target(res["target"])
    recorded = {e["seed"]: e for e in res["episodes"]}
    for i, seed in enumerate(ep.seeds):
        assert ep.returns[i] == recorded[seed]["native_reward"]
        assert metrics.late_field_rmse(ep.fields[i], target.fields) == pytest.approx(recorded[seed]["late_field_rmse"],
                                                                                     rel=1e-12)
        assert metrics.final_field_rmse(ep.fields[i], target.fields) == pytest.approx(
            recorded[seed]["final_field_rmse"], rel=1e-12)


def test_a_cavity_policy_scores_in_evaluation_what_it_scores_in_its_env(quick):
    """The PPO policy as an evaluation controller plays the episode it plays in the env it was
    trained on (zero initial state), with the same return."""
    from pdejepa.eval.rl import load_policy, make_env

    out, _ = quick
    policy, _ = load_policy(out / "rl" / "ppo-zero")
    env = make_env("ns2d", "zero")
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        a, _ = policy.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        obs, reward, done, _, _ = env.step(a)
        total += reward
    res = json.loads((out / "runs" / "native" / "ppo-zero-50" / "results.json").read_text())
    assert res["episodes"][0]["native_reward"] == pytest.approx(total, rel=1e-6)


def test_bad_reproduce_arguments_are_one_line_errors_before_anything_runs(tmp_path, capsys, tiny_transport_corpus):
    out = tmp_path / "r"
    # a corpus of another problem than the checkpoint's: refused before the runs, not after them
    assert main(["reproduce", "--quick", "--only", "aperiodic", "--data", str(tiny_transport_corpus), "--out",
                 str(out)]) == 2
    assert f"--data {tiny_transport_corpus} is a transport1d corpus; the checkpoint's audit reads a ns2d one" in \
        capsys.readouterr().err
    assert not out.exists()
    assert main(["reproduce", "--only", "linear,bogus", "--out", str(out)]) == 2
    assert "unknown sections ['bogus']" in capsys.readouterr().err
    assert main(["reproduce", "--only", "native", "--policies", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert "no RL policies ppo-gym-seeded" in capsys.readouterr().err
    assert not (out / "runs").exists()


def test_a_run_scored_against_an_optimum_reruns_when_the_optimum_does(tmp_path):
    from pdejepa.eval.evaluation import Evaluation
    from pdejepa.reproduce.runs import RunStore

    target = get_problem("ns2d").make_plant().target("linear")

    def runs(iterations):
        store = RunStore(tmp_path, progress=False)
        store.get("opt", Evaluation("optimal", target, (0,), optimal_iterations=iterations))
        store.get("c", Evaluation("constant-2.5", target, (0,), optimum="opt"))
        return store.runs

    first = runs(1)
    assert not first["opt"].reused and not first["c"].reused
    again = runs(1)
    assert again["opt"].reused and again["c"].reused
    changed = runs(2)
    assert not changed["opt"].reused and not changed["c"].reused  # its regret is against the new optimum
    regret = [r["c"].results["summary"]["regret_to_optimum"]["mean"] for r in (first, changed)]
    assert regret[0] != regret[1]


def test_a_stored_run_is_reused_whatever_its_provenance_fields_say(tmp_path):
    """Only what decides the results is compared: the record of where a setting came from, and
    the weights of a checkpoint that a baseline never reads, do not rerun a stored run."""
    from pdejepa.eval.evaluation import Evaluation
    from pdejepa.reproduce.runs import RunStore

    target = get_problem("ns2d").make_plant().target("linear")
    ev = Evaluation("constant-2.5", target, (0,))
    RunStore(tmp_path, progress=False).get("c", ev)
    meta = tmp_path / "runs" / "c" / "run.json"
    stored = json.loads(meta.read_text())
    stored["config"].update(settings_source={"sigma": "tuned"}, weights={"model": "another"})
    meta.write_text(json.dumps(stored))
    store = RunStore(tmp_path, progress=False)
    store.get("c", ev)
    assert store.runs["c"].reused
    stored["config"]["target"]["actions_sha256"] = "0" * 64  # what does decide it
    meta.write_text(json.dumps(stored))
    store = RunStore(tmp_path, progress=False)
    store.get("c", ev)
    assert not store.runs["c"].reused


def test_a_stored_run_whose_results_or_record_were_edited_is_rerun(tmp_path):
    """Only run.json was compared: another run's results.json copied in, a reward or a seed edited,
    an episode dropped, passed for the configuration's (the report's row then another
    controller's); a run.json missing its wall time, or not an object, was a traceback. Each is
    rerun; a store written before run.json recorded its results' hash is checked against the
    configuration's controller, target and seeds."""
    from pdejepa.eval.evaluation import Evaluation
    from pdejepa.reproduce.runs import RunStore

    target = get_problem("ns2d").make_plant().target("linear")
    ev, other = Evaluation("constant-2.5", target, (0, 1)), Evaluation("constant-2", target, (0, 1))
    RunStore(tmp_path, progress=False).get("c", ev)
    RunStore(tmp_path, progress=False).get("d", other)
    run = tmp_path / "runs" / "c"
    good, record = (run / "results.json").read_text(), (run / "run.json").read_text()

    def reused():
        store = RunStore(tmp_path, progress=False)
        store.get("c", ev)
        was = store.runs["c"].reused
        (run / "results.json").write_text(good)  # (rerun: the same results again, bit for bit)
        (run / "run.json").write_text(record)
        return was

    assert reused()
    res = json.loads(good)
    dropped = {**res, "episodes": res["episodes"][:1]}
    edited = {**res, "episodes": [{**res["episodes"][0], "native_reward": 1e6}, res["episodes"][1]]}
    for results in ((tmp_path / "runs" / "d" / "results.json").read_text(), json.dumps(dropped), json.dumps(edited)):
        (run / "results.json").write_text(results)
        assert not reused()
    meta = json.loads(record)
    for bad in ({k: v for k, v in meta.items() if k != "seconds"}, {**meta, "seconds": None},
                {**meta, "seconds": float("nan")}, {**meta, "code": 123}, []):
        (run / "run.json").write_text(json.dumps(bad))
        assert not reused()
    older = {k: v for k, v in meta.items() if k != "results_sha256"}  # a store of before the hash
    (run / "run.json").write_text(json.dumps(older))
    assert reused()
    (run / "run.json").write_text(json.dumps(older))
    (run / "results.json").write_text(json.dumps(dropped))
    assert not reused()


def test_a_run_of_other_code_is_reused_and_named_as_such_or_rerun_when_asked(tmp_path, monkeypatch):
    """run.json names the code that ran it (the sha256 of the package's source); a run of other
    code is reused with that name, and rerun under rerun_other_code."""
    import hashlib

    from pdejepa.eval.evaluation import Evaluation
    from pdejepa.reproduce import runs as module

    root = Path(module.__file__).resolve().parents[1]  # src/pdejepa
    plain = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        plain.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    assert module.code_id() == plain.hexdigest()
    target = get_problem("ns2d").make_plant().target("linear")
    ev = Evaluation("constant-2.5", target, (0,))
    module.RunStore(tmp_path, progress=False).get("c", ev)
    meta = tmp_path / "runs" / "c" / "run.json"
    assert json.loads(meta.read_text())["code"] == module.code_id()
    monkeypatch.setattr(module, "code_id", lambda: "f" * 64)  # the code changed since
    store = module.RunStore(tmp_path, progress=False)
    store.get("c", ev)
    assert store.runs["c"].reused and store.runs["c"].code == plain.hexdigest()
    store = module.RunStore(tmp_path, progress=False, rerun_other_code=True)
    store.get("c", ev)
    assert not store.runs["c"].reused and store.runs["c"].code == "f" * 64
    assert json.loads(meta.read_text())["code"] == "f" * 64
    store = module.RunStore(tmp_path, progress=False, rerun_other_code=True)  # now this code's: reused
    store.get("c", ev)
    assert store.runs["c"].reused


def test_only_controllers_that_read_a_checkpoint_have_their_weights_in_the_configuration(tiny_checkpoint):
    from pdejepa.eval.evaluation import Evaluation
    from pdejepa.eval.registry import reads_checkpoint
    from pdejepa.reproduce.runs import configuration

    target = get_problem("ns2d").make_plant().target("linear")
    assert [reads_checkpoint(c, "ns2d") for c in ("ppo", "latent-tracking", "latent-mppi", "constant-2.5",
                                                   "optimal", "true-mppi", "replay")] == [True] * 3 + [False] * 4
    assert reads_checkpoint("backstepping", "transport1d") is False
    assert configuration(Evaluation("latent-tracking", target, (0,), checkpoint=str(tiny_checkpoint)))["weights"]
    assert configuration(Evaluation("optimal", target, (0,), checkpoint=str(tiny_checkpoint)))["weights"] is None


def test_a_readout_saved_for_another_horizon_decides_only_the_runs_of_that_horizon(tiny_checkpoint, tmp_path):
    """A stored run stays reusable when a readout for another horizon is fitted beside the
    checkpoint's own; a run that plans that many steps reads it, so its weights name it."""
    import shutil

    from pdejepa.eval.evaluation import Evaluation
    from pdejepa.plan.operating_point import operating_points
    from pdejepa.reproduce.runs import configuration

    ckpt = tmp_path / "ckpt"
    shutil.copytree(tiny_checkpoint, ckpt)
    target = get_problem("ns2d").make_plant().target("linear")
    point = operating_points("ns2d")["ke-tracking"]

    def weights(horizon):
        p = point if horizon is None else dataclasses.replace(point, horizon=horizon)
        return configuration(Evaluation("ke-tracking", target, (0,), checkpoint=str(ckpt), point=p))["weights"]

    before = {h: weights(h) for h in (None, 3)}
    for ext in ("json", "safetensors"):
        shutil.copy(ckpt / f"probe-ke.{ext}", ckpt / f"probe-ke-h3.{ext}")
    assert weights(None) == before[None] and weights(4) == before[None]
    assert weights(3) != before[3] and "probe-ke-h3.json" in weights(3)["probes"]


def test_evaluate_runs_a_policy_as_controller_rl(quick, tmp_path, monkeypatch):
    """`evaluate --controller rl --policy DIR` (the algorithm read from the policy) plays the
    episodes the reproduction's PPO run played (on one thread, as it ran)."""
    out, _ = quick
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert main(["evaluate", "--controller", "rl", "--policy", str(out / "rl" / "ppo-zero"), "--zero-initial",
                 "--seeds", "0-1", "--no-plots", "--out", str(tmp_path / "rl")]) == 0
    ours = json.loads((tmp_path / "rl" / "results.json").read_text())
    ref = json.loads((out / "runs" / "native" / "ppo-zero-50" / "results.json").read_text())
    assert [e["native_reward"] for e in ours["episodes"]] == [e["native_reward"] for e in ref["episodes"]]
    assert [e["actions"] for e in ours["episodes"]] == [e["actions"] for e in ref["episodes"]]


def test_at_least_as_good_follows_the_numbers_direction():
    from pdejepa.reproduce.report import Row

    cases = [(-10.0, -9.0, True, True), (-10.0, -11.0, True, False), (0.02, 0.01, False, True),
             (0.02, 0.03, False, False), (2.5, 2.5, False, True), (2.5, 2.4, None, None), (2.5, None, True, None)]
    for paper, ours, higher, verdict in cases:
        assert Row("s", "q", paper, ours, higher).at_least_as_good is verdict, (paper, ours, higher)


def test_a_partial_reproduction_keeps_the_other_sections_rows_of_the_side_by_side_csv(tmp_path):
    """`reproduce --only S` rewrites S's rows of an existing paper_vs_ours.csv and keeps the
    others' in the sections' order; a section with no number of the paper's changes none."""
    from pdejepa.reproduce.cli import write_csv
    from pdejepa.reproduce.sections import Row

    path = tmp_path / "paper_vs_ours.csv"
    full = [Row("linear", "reward", -18.2, -18.6, True), Row("linear", "rmse", 0.0039, 0.0040, False),
            Row("native", "reward", -10.9, -11.0, True)]
    write_csv(path, full)
    before = path.read_text()
    write_csv(path, [], ["transport"])
    assert path.read_text() == before
    write_csv(path, [Row("linear", "reward", -18.2, -18.5, True)], ["linear"])
    rows = list(csv.DictReader(path.open()))
    assert [(r["section"], r["quantity"], float(r["ours"])) for r in rows] == \
        [("linear", "reward", -18.5), ("native", "reward", -11.0)]
    write_csv(path, [Row("native", "reward", -10.9, -10.8, True)])  # a full reproduction writes its rows alone
    assert [r["section"] for r in csv.DictReader(path.open())] == ["native"]
    path.write_text("not,a,report\n")
    with pytest.raises(ValueError, match="not a side-by-side CSV"):
        write_csv(path, [], ["linear"])
    assert path.read_text() == "not,a,report\n"


def test_a_partial_reproduction_keeps_only_a_report_of_the_same_checkpoint_and_scale(tmp_path):
    """`--only` keeps the other sections of the report it replaces only when they were run with its
    checkpoint and scale, and refuses (before any run) a report it cannot read back."""
    from pdejepa.reproduce.cli import Earlier

    report = tmp_path / "r.md"
    rerun = "Rerun: `pdejepa reproduce --only {} --checkpoint ck --out o`"
    report.write_text("# pdejepa reproduce\n\n- date: D\n- code: abc (the sha256)\n"
                      "- checkpoint: `ck` (id 0123abcd), RL policies `p`\n- planner precision: auto; wall time 1 min\n\n"
                      f"## 2. Clean\n\n{rerun.format('linear')}\n\n| a |\n\n"
                      f"## 6. Regulation\n\n{rerun.format('regulation')}\n\nold\n\n"
                      "## Runs\n\n| run | episodes | wall time (s) | this invocation | precision | code |\n|---|\n"
                      "| replay-10 | 10 | 3 | ran | None | this |\n| regulation/x | 10 | 9 | reused | fp32 | def |\n")
    kept = Earlier.read(report, ["regulation"], "ck", quick=False, out=Path("o"), model_id="0123abcd")
    assert list(kept.sections) == ["linear"] and kept.sections["linear"].startswith("## 2. Clean\n")
    assert (kept.date, kept.code) == ("D", "abc")
    assert kept.runs == [["replay-10", "10", "3", "kept", "None", "abc"], ["regulation/x", "10", "9", "kept", "fp32", "def"]]
    with pytest.raises(ValueError, match="sections of another reproduction"):
        Earlier.read(report, ["regulation"], "other", quick=False, out=Path("o"))
    with pytest.raises(ValueError, match="another reproduction"):
        Earlier.read(report, ["regulation"], "ck", quick=True, out=Path("o"))
    with pytest.raises(ValueError, match="another reproduction"):  # its runs are in another store
        Earlier.read(report, ["regulation"], "ck", quick=False, out=Path("o2"))
    with pytest.raises(ValueError, match="made with other weights 0123abcd, not 99999999"):  # a checkpoint retrained
        Earlier.read(report, ["regulation"], "ck", quick=False, out=Path("o"), model_id="99999999")
    with pytest.raises(ValueError, match="made with other precision auto, not bf16"):
        Earlier.read(report, ["regulation"], "ck", quick=False, out=Path("o"), precision="bf16")
    assert Earlier.read(report, ["linear", "regulation"], "other", quick=True).sections == {}  # nothing kept
    for wall in ("ten", "²"):  # (a superscript two is a digit to str.isdigit)
        report.write_text(re.sub(r"\| replay-10 \| 10 \| \S+ \|", f"| replay-10 | 10 | {wall} |", report.read_text()))
        with pytest.raises(ValueError, match="runs table"):
            Earlier.read(report, ["regulation"], "ck", quick=False, out=Path("o"))
