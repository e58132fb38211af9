"""The parallel studies (studies/tasks.py and each study's own command): they complete with `--jobs 2`
on tiny inputs, give the rows `--jobs 1` gives, resume, and stop with one line when a worker dies."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from elastic_context.config import load_params
from studies.tasks import StudyError, read_rows, run_tasks
import study_helpers
from study_helpers import study, study_env
from test_train_real import write_tiny_project
from test_train_sim import write_fake_episodes

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "pid"} for row in rows]


def test_the_same_rows_on_one_and_two_processes_and_a_rerun_resumes(tmp_path):
    tasks = [{"n": n, "sleep": 0.3} for n in range(6)]  # long enough that both workers take some
    one = run_tasks(tasks, study_helpers.square, tmp_path / "one.jsonl", 1, study_helpers.key)
    two = run_tasks(tasks, study_helpers.square, tmp_path / "two.jsonl", 2, study_helpers.key)
    assert strip(one) == strip(two) == [{"n": n, "square": n * n} for n in range(6)]
    assert len({row["pid"] for row in two}) == 2 and os.getpid() not in {row["pid"] for row in two}
    more = run_tasks(tasks + [{"n": 6}], study_helpers.square, tmp_path / "two.jsonl", 2, study_helpers.key)
    assert [row["pid"] for row in more[:6]] == [row["pid"] for row in two]  # kept, not redone
    assert more[6]["square"] == 36 and len(read_rows(tmp_path / "two.jsonl")) == 7


PRELOADED = """
import json, sys
from studies.tasks import run_tasks
import study_helpers
tasks = [{"n": n, "module": "tabnanny"} for n in range(4)]
rows = run_tasks(tasks, study_helpers.loaded, None, 2, study_helpers.key, preload=tuple(sys.argv[1:]))
print(json.dumps([row["loaded"] for row in rows]))
"""


@pytest.mark.parametrize("preload", [[], ["tabnanny"]])
def test_a_pools_workers_start_with_the_modules_it_preloads_and_only_those(preload):
    """`preload` names the modules the tasks import as they run: each worker starts with them (its pool's server imported
    them once); without it the workers start with only the task's own module and what that imports."""
    env = {**study_env(), "PYTHONPATH": os.pathsep.join([study_env()["PYTHONPATH"], str(ROOT / "tests")])}
    done = subprocess.run([sys.executable, "-c", PRELOADED, *preload], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.splitlines()[-1]) == [bool(preload)] * 4


def test_a_failing_task_stops_the_study_with_one_line_and_the_finished_rows_stay(tmp_path):
    out = tmp_path / "rows.jsonl"
    with pytest.raises(StudyError, match=r"^task -1 failed: ValueError: negative: -1$"):
        run_tasks([{"n": 0}, {"n": 1}, {"n": -1, "sleep": 1.0}], study_helpers.square, out, 2, study_helpers.key)
    assert {row["n"] for row in read_rows(out)} == {0, 1}


@pytest.fixture(scope="module")
def tiny_real(tmp_path_factory):
    """Synthetic recordings of 8 textiles, their dataset.h5 and a few-epoch params.yaml."""
    return write_tiny_project(tmp_path_factory.mktemp("tiny-real"))


def test_real_pulling_on_other_seeds_writes_beside_the_committed_record_not_over_it():
    from studies.real_pulling.__main__ import default_out

    assert default_out([0, 1, 2, 3, 4, 5]).name == "pulling_real_seeds0-5.md"  # the committed record
    assert default_out([24, 25, 26, 27, 28, 29, 30, 31]).name == "pulling_real_seeds24-31.md"
    assert default_out([7, 3]).name == "pulling_real_seeds3_7.md" and default_out([4]).name == "pulling_real_seeds4.md"


def test_real_pulling_completes_at_two_jobs_with_the_rows_of_one(tiny_real, tmp_path):
    common = ["studies.real_pulling", "--seeds", "0", "1", "--n-ec", "1", "--splits", "stitch", "--folds", "2",
              "--params", str(tiny_real / "params.yaml"), "--dataset", str(tiny_real / "dataset.h5")]
    two = study(*common, "--jobs", "2", "--out", str(tmp_path / "two.md"))
    assert two.returncode == 0, two.stderr[-3000:]
    assert "0 of 4 runs already in" in two.stdout and "4/4 runs" in two.stdout
    one = study(*common, "--jobs", "1", "--out", str(tmp_path / "one.md"))
    assert one.returncode == 0, one.stderr[-3000:]
    rows = read_rows(tmp_path / "two.jsonl")
    assert sorted((r["model"], r["seed"]) for r in rows) == [("ec_curve", 0), ("ec_curve", 1), ("mlp", 0), ("mlp", 1)]
    assert all(r["test"] and r["calibration"] for r in rows)
    by_key = lambda rows: sorted(rows, key=lambda r: (r["model"], r["seed"]))  # noqa: E731
    assert by_key(read_rows(tmp_path / "one.jsonl")) == by_key(rows)
    assert (tmp_path / "two.md").read_text() == (tmp_path / "one.md").read_text()
    assert "## The stitch split" in (tmp_path / "two.md").read_text()


def test_real_textile_calibration_judges_both_margins_on_the_same_plans_at_two_jobs(tiny_real, tmp_path):
    out = tmp_path / "textile.md"
    done = study("studies.real_textile_calibration", "--seeds", "0", "1", "2", "3", "--n-ec", "1", "--folds", "2",
                 "--jobs", "2", "--params", str(tiny_real / "params.yaml"), "--dataset", str(tiny_real / "dataset.h5"),
                 "--out", str(out))
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(read_rows(out.with_suffix(".jsonl"))) == 2 * 4  # models × seeds
    verdicts = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(verdicts) == {"mlp/nec1", "ec_curve/nec1", "monotone cubic/nec1"}
    # the tiny dataset's stitch runs calibrate on 4 textiles: the smallest level they promise is 1/5
    assert all(v["level"] == pytest.approx(1 / 5) for v in verdicts.values())
    text = out.read_text()
    assert "| 1 | ec_curve | by textile | 20.0 % of textiles |" in text and "| 1 | ec_curve | by pull (today's) | 5.0 % of plans |" in text
    for v in verdicts.values():
        bound = v["textile_rate"] if v["textile_low"] is None else v["textile_low"]  # none or all violated: no spread
        holds = bound <= v["level"] and v["textile_efficiency"] >= 0.6
        assert v["holds"] == holds


def test_a_study_given_a_missing_dataset_says_so_in_one_line(tmp_path):
    done = study("studies.real_textile_calibration", "--dataset", str(tmp_path / "absent.h5"), "--out",
                 str(tmp_path / "out.md"))
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [
        f"real_textile_calibration: error: {tmp_path / 'absent.h5'}: no such dataset (run the load_real stage first)"]


def test_real_calibration_folds_completes_at_two_jobs(tiny_real, tmp_path):
    out = tmp_path / "folds.md"
    done = study("studies.real_calibration_folds", "--folds", "2", "--contexts", "first", "--seeds", "0", "1", "--jobs", "2",
                 "--params", str(tiny_real / "params.yaml"), "--dataset", str(tiny_real / "dataset.h5"), "--out", str(out))
    assert done.returncode == 0, done.stderr[-3000:]
    calibrated = load_params(tiny_real / "params.yaml").train_real.calibrated_n_ec
    assert len(read_rows(out.with_suffix(".jsonl"))) == 2 * 2 * len(calibrated)  # models × seeds × n_EC, one setting
    assert "| 2 | first |" in out.read_text()


def test_real_model_selection_completes_on_the_tiny_dataset(tiny_real):
    done = study("studies.real_model_selection", "--dataset", str(tiny_real / "dataset.h5"), "--seeds", "0", "1",
                 "--n-ec", "1", "--candidates", "u-gate_u-8", "--epochs", "5")
    assert done.returncode == 0, done.stderr[-3000:]
    assert re.search(r"u-gate_u-8 +1 +\d+\.\d+ ± \d+\.\d+ +\d+\.\d+ +\d/2", done.stdout), done.stdout


def test_a_worker_killed_mid_run_stops_the_study_within_seconds_with_one_line_and_keeps_its_rows(tiny_real, tmp_path):
    params = yaml.safe_load((tiny_real / "params.yaml").read_text())
    params["train_real"]["epochs"] = 400  # runs of a second or two: there is a middle to kill a worker in
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    env = study_env()
    out = tmp_path / "pulls.md"
    process = subprocess.Popen(
        [sys.executable, "-m", "studies.real_pulling", "--seeds", *map(str, range(8)), "--n-ec", "1", "--splits",
         "stitch", "--folds", "2", "--params", str(tmp_path / "params.yaml"), "--dataset", str(tiny_real / "dataset.h5"),
         "--jobs", "2", "--out", str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rows = out.with_suffix(".jsonl")
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None and len(read_rows(rows)) < 1:
        time.sleep(0.2)
    assert process.poll() is None, process.communicate()[1][-3000:]
    servers = [child for child in psutil.Process(process.pid).children() if "forkserver" in " ".join(child.cmdline())]
    assert len(servers) == 1  # the pool's workers are forked from it (elastic_context.cluster.compute.local_pool)
    workers = servers[0].children()
    assert len(workers) == 2
    finished = len(read_rows(rows))
    workers[0].send_signal(signal.SIGKILL)
    killed = time.monotonic()
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1 and time.monotonic() - killed < 20
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("real_pulling: error: task {") and "a worker process died" in lines[0]
    kept = read_rows(rows)
    assert len(kept) >= finished and all(r["test"] for r in kept)  # every finished row stays, whole
    psutil.wait_procs(workers, timeout=10)
    assert not any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers)


def test_real_extrapolation_select_report_and_worst_case_complete_at_two_jobs(tiny_real, tmp_path):
    common = ["--params", str(tiny_real / "params.yaml"), "--dataset", str(tiny_real / "dataset.h5"), "--jobs", "2",
              "--records", str(tmp_path), "--seeds", "0"]
    done = study("studies.real_extrapolation", "select", *common, "--n-ec", "1")
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_rows(tmp_path / "real_extrapolation_selection.jsonl")
    # cut and full; ec_curve's 2 tails × 7 extensions and the MLP: 15 rows a protocol
    assert len(rows) == 2 * 15 and {r["protocol"] for r in rows} == {"cut", "full"}
    assert (tmp_path / "real_extrapolation_selection.md").is_file()
    done = study("studies.real_extrapolation", "report", *common)
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(read_rows(tmp_path / "real_nec_seeds0-0" / "runs.jsonl")) == 8  # 2 models × n_EC 0, 1 × 2 splits
    assert (tmp_path / "real_nec_seeds0-0" / "real_nec.md").is_file()


def test_real_extrapolation_worst_case_gives_the_committed_table_from_the_committed_runs(tmp_path):
    here = ROOT / "studies" / "real_extrapolation"
    for record in here.glob("real_extrapolation_*.jsonl"):
        shutil.copy(record, tmp_path)
    done = study("studies.real_extrapolation", "worst-case", "--records", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "real_extrapolation_worst_case.md").read_text() == (here / "real_extrapolation_worst_case.md").read_text()


@pytest.fixture(scope="module")
def fake_episodes(tmp_path_factory):
    return write_fake_episodes(tmp_path_factory.mktemp("fake-sim") / "episodes")


def sim_params(directory: Path, **train_sim) -> Path:
    path = directory / "params.yaml"
    path.write_text(yaml.safe_dump({"train_sim": {"epochs": 2, "batch_size": 16, "folds": 3, "val_textiles": 1,
                                                  "val_rollout_every": 1, **train_sim}}))
    return path


def test_sim_design_completes_at_two_workers_and_resumes(fake_episodes, tmp_path):
    out = tmp_path / "design.jsonl"
    command = ["studies.sim_design", "--episodes", str(fake_episodes), "--params", str(sim_params(tmp_path)),
               "--variants", "baseline", "ec1", "--seeds", "0", "--workers", "2", "--out", str(out)]
    done = study(*command)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_rows(out)
    assert sorted(r["variant"] for r in rows) == ["baseline", "ec1"] and all(r["set"] == {} for r in rows)
    assert "baseline/ec1" in done.stdout
    again = study(*command)
    assert again.returncode == 0 and "2 of 2 runs already in" in again.stdout and len(read_rows(out)) == 2


def test_sim_schedule_completes_at_two_workers(fake_episodes, tmp_path):
    done = study("studies.sim_schedule", "--epochs", "2", "--variants", "baseline", "ec1", "--workers", "2",
                 "--params", str(sim_params(tmp_path)), "--episodes", str(fake_episodes), "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "sim_schedule.json").read_text())
    assert [run["variant"] for run in summary["runs"]] == ["baseline", "ec1"]
    assert (tmp_path / "sim_schedule.png").stat().st_size > 0


def test_table1_paper_completes_at_two_workers(fake_episodes, tmp_path):
    out = tmp_path / "budget.jsonl"
    done = study("studies.table1_paper", "--params", str(sim_params(tmp_path)), "--episodes", str(fake_episodes),
                 "--budgets", "1", "2", "--seeds", "0", "--workers", "2", "--out", str(out),
                 "--figure", str(tmp_path / "budget.png"))
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_rows(out)
    assert sorted(r["variant"] for r in rows) == ["baseline", "ec1"] and all(set(r["by_budget"]) == {"1", "2"} for r in rows)
    assert "| 1 |" in done.stdout and "| 2 |" in done.stdout


def test_sim_levers_completes_at_two_workers_on_the_tiny_scene(tmp_path):
    params = tmp_path / "tiny.yaml"
    params.write_text(yaml.safe_dump({"simulate": yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())["simulate"]}))
    out = tmp_path / "levers.json"
    done = study("studies.sim_levers", "--k", "119", "--workers", "2", "--params", str(params), "--out", str(out))
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(out.read_text())
    assert [row["lever"] for row in result["rows"]][0] == "current" and len(result["rows"]) == 5
    assert result["bullet_profile_ms_per_step"]["internalSingleStepSimulation"] > 0


def test_sim_stiffening_fits_and_simulates_at_two_jobs_on_the_tiny_scene_and_writes_its_verdict(tmp_path):
    params = tmp_path / "tiny.yaml"
    profile = yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())
    params.write_text(yaml.safe_dump({"simulate": profile["simulate"]}))
    out = tmp_path / "stiffening.jsonl"
    (tmp_path / "real").mkdir()
    dataset = write_tiny_project(tmp_path / "real") / "dataset.h5"
    textiles = ["Yarn Rib X", "Yarn Seed Y"]
    done = study("studies.sim_stiffening", "--jobs", "2", "--evaluations", "4", "--reference-k", "70", "--params",
                 str(params), "--dataset", str(dataset), "--out", str(out), "--textiles", *textiles)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_rows(out)
    assert sorted((row["kind"], row["name"]) for row in rows) == sorted(
        [("reference", "70")] + [(kind, name) for name in textiles for kind in ("fit", "fit_flat")])
    for row in rows:
        if row["kind"] == "fit":
            assert len(row["attempts"]) == 4 and row["episode"] is not None
            assert row["best"]["rms_of_peak"] == min(a["rms_of_peak"] for a in row["attempts"] if a["rms_of_peak"])
        if row["kind"] == "fit_flat":
            assert len(row["attempts"]) == 2 and {a["crimp"] for a in row["attempts"]} == {0.0}
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["word"] in ("go", "no-go")
    text = out.with_suffix(".md").read_text()
    assert f"**Verdict: {summary['word']}.**" in text and out.with_name("stiffening_curves.png").stat().st_size > 1000
