"""sm-reproduce in quick mode: the whole pipeline (every case, figures, results.md, statistics),
its resume after an interruption, and its CLI alias scripts/reproduce.py."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from sm_msgs_py import signals
import torch

from proc_util import REPO
from sm_learner.experiment import reproduce as rp

CASES = tuple(c.name for c in rp.select(rp.schedule("quick"), None))   # the paper's grid (group main)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    torch.set_num_threads(1)
    results = rp.run(None, out, mode="quick", progress=False)
    return out, results


def test_quick_mode_runs_every_case_and_writes_results(quick_run):
    out, results = quick_run
    assert set(results) == set(CASES) == {"discrete", "arm", "arm_rgb_h25", "arm_rgb_h3",
                                          "discrete_MTM_selu", "discrete_MTM_relu", "mujoco_arm", "mujoco_arm_h8"}
    for name, res in results.items():
        case = rp.schedule("quick")[name]
        assert res["steps_done"] == case.steps
        assert set(res["regimes"]) == set(case.regimes)
        for v in res["regimes"].values():
            assert len(v["Q_p_trials"]) == case.trials == 2
            assert all(0 < q < 1 for q in v["Q_p_trials"] + v["Q_h_trials"])
            assert all(np.isfinite(v["loss_trials"]))
        hist = (out / name / f"{case.regimes[0]}.csv").read_text().splitlines()
        steps = sorted({int(r.split(",")[0]) for r in hist[1:]})
        assert steps == sorted(set(range(0, case.steps + 1, case.eval_every)) | {case.steps})
        assert not list((out / name).glob("checkpoint_*"))
    # MM on the arm never visits probe states inside objects: the visited variant is reported
    # beside the headline, over a subset.
    assert all(0 < f <= 1 for f in results["arm"]["regimes"]["MM"]["visited_fraction"])
    assert results["arm_rgb_h25"]["config"]["dim_h"] == 25
    md = (out / "results.md").read_text()
    for name in CASES:
        assert f"| {name} |" in md
    assert "≈ 0.014" in md and "Machine:" in md and "Missing" not in md and "Controls and ablations" not in md
    # the untrained network beside every row; Q_h on the top principal components where dim_H > dim(p)
    for v in results["arm"]["regimes"].values():
        assert len(v["Q_p_untrained_trials"]) == 2 and all(0 < q < 1 for q in v["Q_p_untrained_trials"])
        assert "Q_h_pc_trials" not in v
    assert len(results["arm_rgb_h25"]["regimes"]["MMT"]["Q_h_pc_trials"]) == 2
    assert len(results["mujoco_arm_h8"]["regimes"]["MM"]["Q_h_pc_trials"]) == 2
    assert "untrained Q_p / Q_h" in md and "sample standard deviation" in md
    assert "(1 torch thread(s) per part)" in md
    before = torch.get_num_threads()
    try:    # the header says what the parts recorded, not this process's setting (it said 2 in the default run)
        torch.set_num_threads(2)
        again = rp.results_markdown([rp.schedule("quick")[n] for n in CASES], results, "quick", out_dir=out)
        assert "(1 torch thread(s) per part)" in again
    finally:
        torch.set_num_threads(before)
    assert re.search(r"^Wall time of the run \(main\): \d+h\d\dm ", md, re.M), md
    # Two trials per regime cannot reach p < 0.01 (the exact one-sided U test's smallest p is 1/6).
    verdict_rows = [line for line in md.splitlines() if "Q_p(MM" in line]
    assert len(verdict_rows) == 8 and all("NOT shown" in r for r in verdict_rows)
    figs = out / "figures"
    for name in CASES:
        assert (figs / f"{name}_curves.png").stat().st_size > 5000
    assert not list(figs.glob("*.svg"))  # SVG only on request (--svg): they weigh megabytes
    for r in ("MTM", "MM", "MMT"):
        assert (figs / f"arm_projection_{r}.png").exists() and (figs / f"discrete_projection_{r}.png").exists()
    assert (figs / "arm_spread_MMT.png").exists() and (figs / "arm_rgb_h25_projection_MMT.png").exists()


def test_finished_cases_are_kept_on_a_second_call(quick_run):
    out, results = quick_run
    again = rp.run(["discrete"], out, mode="quick", progress=False, figures=False)
    assert again["discrete"] == results["discrete"]


def test_interrupted_case_resumes_to_the_uninterrupted_result(quick_run, tmp_path, monkeypatch):
    """Ctrl-C as it arrives: a stop request (sm_msgs_py.signals) right after the checkpoint of step
    100; the Trainer ends between two steps and the case stops there, its checkpoint kept."""
    out, results = quick_run
    import sm_learner.run as train_run
    real_save = train_run.save_checkpoint
    stop = signals.install()

    def save_then_stop(trainer, path, **kw):
        real_save(trainer, path, **kw)
        if trainer.step_count == 100:
            stop.request()

    monkeypatch.setattr(train_run, "save_checkpoint", save_then_stop)
    try:
        with pytest.raises(signals.Interrupted):
            rp.run(["discrete"], tmp_path, mode="quick", progress=False, figures=False)
    finally:
        stop.restore()
    assert (tmp_path / "discrete" / rp.CHECKPOINT.format("MTM")).exists()
    assert not (tmp_path / "discrete" / rp.RESULT.format("MTM")).exists()
    assert "Missing (not run or not finished): discrete" in (tmp_path / "results.md").read_text()
    monkeypatch.setattr(train_run, "save_checkpoint", real_save)
    resumed = rp.run(["discrete"], tmp_path, mode="quick", progress=False, figures=False)["discrete"]
    for r, v in results["discrete"]["regimes"].items():
        assert resumed["regimes"][r]["Q_p_trials"] == v["Q_p_trials"]
        assert resumed["regimes"][r]["loss_trials"] == v["loss_trials"]
    assert (tmp_path / "discrete" / "MTM.csv").read_text().count("\n") == \
        (out / "discrete" / "MTM.csv").read_text().count("\n")


def test_mann_whitney_verdicts_follow_the_data():
    lo, hi = list(np.linspace(0.01, 0.02, 10)), list(np.linspace(0.05, 0.06, 10))
    assert rp.mann_whitney_less(lo, hi) < 1e-4
    assert rp.mann_whitney_less(hi, lo) > 0.99
    res = {"arm": {"regimes": {"MTM": {"Q_p_trials": hi}, "MM": {"Q_p_trials": hi[::-1]},
                               "MMT": {"Q_p_trials": lo}}}}
    v = {x["hypothesis"]: x for x in rp.verdicts(res)}
    assert not v["Q_p(MM) < Q_p(MTM)"]["holds"] and v["Q_p(MMT) < Q_p(MM)"]["holds"]


def test_quick_ablations_write_their_section_beside_the_grid(quick_run, tmp_path_factory):
    """--cases ablations in quick mode, into the grid's folder: results.md then holds the grid and
    a "Controls and ablations" section with every table and its verdicts (2 trials: never 'holds')."""
    out, _ = quick_run
    ab = rp.run(["ablations"], out, mode="quick", progress=False, figures=False)
    assert set(ab) == {c.name for c in rp.schedule("quick").values() if c.group == "ablation"}
    assert ab["arm_A6"]["config"]["world_params"] == {"translation_amplitude": 6.0}
    assert ab["arm_long"]["steps_done"] == 2 * rp.schedule("quick")["arm"].steps
    md = (out / "results.md").read_text()
    assert "| arm | MTM |" in md and "## Controls and ablations" in md, md
    section = md.split("## Controls and ablations", 1)[1]
    for title in ("Translation amplitude", "The long run", "coordinates", "Activation and initialisation", "Sensor noise"):
        assert title in section, title
    amp_rows = [ln for ln in section.splitlines() if ln.startswith("| ±") and "clear_reach" in ln]
    assert len(amp_rows) == 6, amp_rows                      # ±12/9/6, clear_reach on and off
    assert "MM on the probe states it can visit" in section
    assert "ReLU, Glorot init (as SELU)" in section and "| noise 5 % |" in section
    assert "Q_p(MM) < Q_p(MTM) holds in none" in section      # 2 trials can never reach p < 0.01
    assert re.search(r"^Wall time of the run \(ablations\): ", md, re.M)
    assert "Missing controls and ablations" not in md
    # a partial section names what it lacks (a row left out is not a row that passed)
    table = rp.schedule("quick")
    partial = {k: v for k, v in rp.finished(table, out, 0).items() if k not in ("arm_noise5", "discrete_integer")}
    partial["arm_open"] = {**partial["arm_open"], "regimes": {r: v for r, v in partial["arm_open"]["regimes"].items()
                                                               if r != "MMT"}}     # one part not finished
    md = rp.results_markdown(list(table.values()), partial, "quick", wall_s={}, out_dir=out)
    assert "Missing controls and ablations (not run or not finished): arm_open, discrete_integer, arm_noise5." in md


def test_cli_alias_and_bad_case(tmp_path):
    r = subprocess.run([sys.executable, "scripts/reproduce.py", "--quick", "--cases", "discrete,nope",
                        "--out", str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "cases=nope" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "scripts/reproduce.py", "--quick", "--trials", "1"], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--trials=1" in r.stderr
    assert json.loads(json.dumps(rp.schedule("paper")["arm"].config_key(0)))["steps"] == 2_000_000


def test_arm_diagnostic_clear_reach_disk_makes_mm_sensation_nearly_affine():
    """scripts/arm_experiments.py diag: with objects kept off the reach disk, none of it is covered
    and an affine map of p explains far more of the MM sensation than in the rooms before."""
    r = subprocess.run([sys.executable, "scripts/arm_experiments.py", "diag", "--quick"], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = {line.split("|")[1].strip(): line.split("|") for line in r.stdout.splitlines() if line.startswith("| ")}
    before, clear = rows["before (objects anywhere)"], rows["clear reach disk (default)"]
    assert json.loads(clear[2]) == [0.0, 0.0] and max(json.loads(before[2])) > 0.05
    r2 = lambda row: float(row[3].split()[0])  # noqa: E731
    assert r2(clear) > r2(before) + 0.3


def test_a_part_child_never_starts_children_of_its_own(tmp_path):
    """--jobs defaults to the cores; a part's child process must still run its one part itself."""
    case = rp.schedule("quick")["discrete"].parts()[0]
    cmd = rp.Options(out=tmp_path, mode="quick").part_command(case)
    assert cmd[cmd.index("--jobs") + 1] == "1" and cmd[cmd.index("--part") + 1] == "MTM"
    r = subprocess.run(cmd + ["--no-figures"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "child processes" not in r.stderr, r.stderr
    assert (tmp_path / "discrete" / rp.RESULT.format("MTM")).exists()
    # the parent then starts no child for it (each took ~25 s to import and find its part done)
    from sm_learner.experiment.reproduce.parallel import run_children

    class Recording(rp.Options):
        def part_command(self, c):
            started.append(c.name)
            return super().part_command(c)
    started: list = []
    run_children([case], Recording(out=tmp_path, mode="quick", jobs=2))
    assert started == []


def test_parts_are_scheduled_longest_first_ties_in_case_order():
    from sm_learner.experiment.reproduce.cases import longest_first, schedule, select
    units = [u for c in select(schedule("full", None, 1.0), ["ablations"]) for u in c.parts()]
    order = longest_first(units)
    work = [u.steps * u.trials for u in order]
    assert work == sorted(work, reverse=True) and sorted(map(id, order)) == sorted(map(id, units))
    assert order[0].name == "arm_long"               # the 8x run first, not alone at the end
    same = [(u.name, u.tag) for u in order if u.steps * u.trials == work[-1]]
    assert same == [(u.name, u.tag) for u in units if u.steps * u.trials == work[-1]]


def test_the_plan_packs_parts_as_the_run_does():
    from sm_learner.experiment.reproduce.plan import makespan
    assert makespan([5, 4, 3, 3, 3], 2) == 10          # 5+3+... : workers end at 8 and 10
    assert makespan([5, 4, 3, 3, 3], 1) == 18 and makespan([5, 4], 4) == 5 and makespan([], 2) == 0


def test_the_plan_measures_counts_and_keeps_finished_parts(quick_run, tmp_path, capsys):
    """--plan runs nothing: every part's work is steps x trials, its FLOPs that times the network's
    count; parts finished in --out are kept (no time), and the command writes no file."""
    from sm_learner.experiment.reproduce.plan import plan
    from sm_learner.model import flops_per_model_step
    import shutil
    out = tmp_path / "out"                              # the quick run's discrete case alone, finished
    shutil.copytree(quick_run[0] / "discrete", out / "discrete")
    cases = rp.select(rp.schedule("quick"), ["discrete", "arm_long"])
    p = plan(cases, out, 0, jobs=2, seconds=0.05)
    assert [(c.part.name, c.part.tag) for c in p.parts] == [("arm_long", "MTM"), ("arm_long", "MM"),
                                                             ("discrete", "MTM"), ("discrete", "MM"), ("discrete", "MMT")]
    for c in p.parts:
        assert c.model_steps == c.part.steps * c.part.trials and c.rate > 0
        assert c.flops == c.model_steps * flops_per_model_step(c.motor_dim, c.sensation_dim, c.part.dim_h)
        assert c.done == (c.part.name == "discrete")
    assert [c.part.name for c in p.todo] == ["arm_long", "arm_long"] and p.sgemm_gflops > 0
    assert p.wall_s == max(c.seconds for c in p.todo) and p.floor_s > 0
    assert rp.main(["--plan", "--quick", "--cases", "discrete", "--out", str(tmp_path / "new")]) == 0
    text = capsys.readouterr().out
    assert "To run: 3 of 3 parts" in text and "| discrete/MMT | 2 | 200 | 400 |" in text and "Floor:" in text
    assert not (tmp_path / "new").exists()


def test_ctrl_c_during_the_plan_ends_it_without_a_traceback(tmp_path):
    """--plan measures for about a second a network: a Ctrl-C then stops it at once, exit 130."""
    import signal as sig
    from proc_util import reap, start, wait_for
    log = tmp_path / "plan.log"
    p = start(["-m", "sm_learner.experiment.reproduce", "--plan", "--cases", "all", "--out", str(tmp_path / "o")], log)
    try:
        assert wait_for(lambda: "measuring" in log.read_text(), 120), log.read_text()
        p.send_signal(sig.SIGINT)
        rc = p.wait(timeout=60)
    finally:
        reap([p])
    text = log.read_text()
    assert rc == 130 and "Traceback" not in text and "interrupted" in text, text[-2000:]
