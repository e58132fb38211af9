"""The whole pipeline on the tiny profile, in a temporary copy of the project: `dvc repro` from raw
data to reports, killed (-9) once during `simulate` and once during `train_sim` and rerun; then
determinism, a no-op second repro, and team sharing through a temporary DVC remote."""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import h5py
import pytest
import yaml
from mlflow.tracking import MlflowClient

from elastic_context.cluster import dask_tls
from elastic_context.cluster import compute
from elastic_context.tracking import mlflow_runs
from elastic_context.config import profile_params
from elastic_context.sim import storage
from elastic_context.reports import glance
from queue_wait import wait_until_done
from servers import free_port, start, stop, wait_until_healthy
from study_helpers import study

ROOT_TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(ROOT_TOOLS))
import compare_outputs  # noqa: E402  (tools/compare_outputs.py: a maintainer's script, not a package module)

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
UP_TO_DATE = "Data and pipelines are up to date."
GENERATED = ("metrics", "results", "reports", "dvc.lock")  # outputs of the repo's own runs: the copy makes its own
RECORDINGS_IMPORT = "data/raw/stitch-by-stitch.dvc"


def project_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split("\0")
    return [Path(p) for p in listed if p and (ROOT / p).is_file() and not p.startswith(GENERATED)]


def environment(repo: Path, tracking_uri: bool = True) -> dict[str, str]:
    """PATH with this venv first; MLFLOW_TRACKING_URI at the copy's store, or unset to exercise the
    default (the repository root's mlflow.db, also from inside DVC's temporary experiment copies)."""
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("MLFLOW_TRACKING_URI", None)
    if tracking_uri:
        env["MLFLOW_TRACKING_URI"] = f"sqlite:///{repo / 'mlflow.db'}"
    env.pop("DVC_EXP_NAME", None)
    return env


def sh(repo: Path, *command: str, timeout: float = 600, stdout_only: bool = False, tracking_uri: bool = True) -> str:
    completed = subprocess.run(command, cwd=repo, env=environment(repo, tracking_uri), capture_output=True,
                               text=True, timeout=timeout)
    assert completed.returncode == 0, f"{' '.join(command)} failed:\n{completed.stdout[-3000:]}\n{completed.stderr[-3000:]}"
    return completed.stdout if stdout_only else completed.stdout + completed.stderr


def repro_until(repo: Path, ready, timeout: float = 300) -> None:
    """Start `dvc repro`, wait until `ready()` holds, then kill -9 its whole process group."""
    log = repo.parent / "interrupted-repro.log"
    with open(log, "w") as output:
        process = subprocess.Popen(["dvc", "repro"], cwd=repo, env=environment(repo), stdout=output,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + timeout
    try:
        while not ready():
            assert process.poll() is None, f"dvc repro ended before it was to be killed:\n{log.read_text()[-3000:]}"
            assert time.monotonic() < deadline, "dvc repro never reached the point where it was to be killed"
            time.sleep(0.2)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def new_project(directory: Path) -> Path:
    repo = directory / "project"
    for relative in project_files():
        (repo / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / relative, repo / relative)
    merged, _ = profile_params("tiny", ROOT / "params.yaml", ROOT / "profiles")
    (repo / "params.yaml").write_text(yaml.safe_dump(merged, sort_keys=False))
    # the recordings as the project imports them (data/raw/stitch-by-stitch.dvc), from a path relative
    # to data/raw/ as there: the queued experiments below run with the default real.source_dir
    (repo / RECORDINGS_IMPORT).unlink()
    source = yaml.safe_load((ROOT / RECORDINGS_IMPORT).read_text())["deps"][0]["path"]
    source = os.path.relpath((ROOT / "data/raw" / source).resolve(), repo / "data/raw")
    sh(repo, "git", "init", "-q", "-b", "main")
    sh(repo, "dvc", "import-url", source, "data/raw/stitch-by-stitch")
    sh(repo, "git", "-c", "user.name=test", "-c", "user.email=test@example.com", "commit", "-q", "--allow-empty", "-m", "x")
    sh(repo, "dvc", "remote", "add", "-d", "-f", "team", str(directory / "remote"))
    commit(repo, "the tiny profile")
    return repo


def commit(repo: Path, message: str) -> None:
    sh(repo, "git", "add", "-A")
    sh(repo, "git", "-c", "user.name=test", "-c", "user.email=test@example.com", "commit", "-q", "-m", message)


def episode_files(repo: Path) -> list[Path]:
    return sorted((repo / "data/sim/episodes").glob("k*.h5"))


def temporaries(repo: Path) -> list[Path]:
    return [p for top in ("data", "metrics", "results", "reports") for p in (repo / top).rglob("*.tmp")]


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    directory = tmp_path_factory.mktemp("pipeline")
    repo = new_project(directory)
    facts = {}

    repro_until(repo, lambda: len(episode_files(repo)) >= 1)
    facts["episodes_when_killed"] = [p.name for p in episode_files(repo)]
    facts["readable_after_kill"] = all(storage.read_episode(p).k > 0 for p in episode_files(repo))

    sim_metrics, sim_records = repo / "metrics/train_sim", repo / "results/mlflow_runs/train_sim"
    repro_until(repo, lambda: any(sim_records.glob("*/*.json")), timeout=400)
    facts["sim_metrics_when_killed"] = sorted(str(p.relative_to(sim_metrics)) for p in sim_metrics.glob("*/*.json"))
    facts["json_valid_after_kill"] = all(json.loads(p.read_text()) for p in sim_metrics.glob("*/*.json"))
    facts["records_when_killed"] = {p.relative_to(repo): p.read_text() for p in sim_records.glob("*/*.json")}

    facts["final_repro"] = sh(repo, "dvc", "repro", timeout=600)
    return repo, directory, facts


def test_interrupted_repro_completes_and_reuses_only_sound_work(pipeline):
    repo, _, facts = pipeline
    assert facts["episodes_when_killed"] and facts["readable_after_kill"]
    assert facts["sim_metrics_when_killed"] and facts["json_valid_after_kill"]
    # the runs train_sim had finished when it was killed were kept, not trained again (their records are as they were)
    assert facts["records_when_killed"] and all((repo / path).read_text() == text
                                                for path, text in facts["records_when_killed"].items())
    assert "train_sim: 4 of 4 run(s) to train" not in facts["final_repro"]
    summary = json.loads((repo / "data/sim/summary.json").read_text())
    assert summary["n_textiles"] == 4 and not summary["failures"]
    # the rerun after the first kill reused every episode that was finished when it was killed
    reused = json.loads((repo / "data/sim/timings.json").read_text())["reused"]
    assert set(facts["episodes_when_killed"]) <= {f"k{k:g}.h5" for k in reused}
    assert temporaries(repo) == []
    assert UP_TO_DATE in sh(repo, "dvc", "status")
    # outputs only where the stages declare them: everything else git sees is unchanged
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    declared = {out["path"] for stage in lock.values() for out in stage.get("outs", [])}
    changed = [line[3:] for line in sh(repo, "git", "status", "--porcelain", "--untracked-files=all").splitlines()]
    ignores = {f"{Path(out).parent}/.gitignore" for out in declared}  # DVC keeps its cached outputs out of git
    undeclared = [path for path in changed if path != "dvc.lock" and path not in ignores
                  and not any(path == out or path.startswith(out.rstrip("/") + "/") for out in declared)]
    assert changed and undeclared == []


DATASET_OF = {"sim-force-forecasting": ("data/sim/episodes",), "real-force-forecasting": ("data/real/dataset.h5",)}


def test_reports_and_mlflow_runs_hold_finite_non_trivial_values(pipeline):
    repo, _, _ = pipeline
    table = json.loads((repo / "reports/table1_detail.json").read_text())
    assert set(table["rows"]) == {"baseline", "ec1"}
    for row in table["rows"].values():
        assert row["n"] == 2 and all(math.isfinite(row[k]) and row[k] > 0 for k in ("force_mse_mean", "graph_mse_mean"))
    assert math.isfinite(table["ratios"]["baseline_over_ec1"]) and "ec1_vs_baseline" in table["comparisons"]
    declared = json.loads((repo / "reports/table1.json").read_text())
    assert declared["force_mse"] == {v: row["force_mse_mean"] for v, row in table["rows"].items()}
    real = json.loads((repo / "reports/real_nec_detail.json").read_text())["stitch"]
    assert [row["n_ec"] for row in real["rows"]] == [0, 1]
    assert all(math.isfinite(row[f"{m}_mse_mean"]) and row[f"{m}_mse_mean"] > 0 for row in real["rows"] for m in ("mlp", "ec_curve"))
    for name in ("index.html", "table1.md", "real_nec.md", "figures/real_mse_vs_nec.png", "figures/sim_forecasts.png",
                 "figures/sim_error_by_k.png", "figures/real_beyond_range.png",
                 "figures/fig3_sim_stress_strain.png", "figures/fig6a_real_force_profiles.png", "sim_to_real.md",
                 "figures/sim_to_real_mse_vs_nec.png"):
        assert (repo / "reports" / name).stat().st_size > 500, name
    # the results at a glance lead the page, with its four headline figures; then 9 figures of the reports
    assert (repo / "reports/index.html").read_text().count("data:image/png;base64,") == 13
    assert (repo / "reports/glance.md").read_text().startswith("**Run:** profile `tiny`")
    assert {row["key"] for row in json.loads((repo / "reports/glance.json").read_text())["rows"]} >= {
        "table1_force", "fig6b_no_ec", "pull_sim_rate", "pull_sim_textile_rate", "pull_sim_textile_efficiency",
        "sim_to_real_mlp", "sim_to_real_ec_curve"}
    pull = json.loads((repo / "reports/pull.json").read_text())
    assert set(pull["sim"]) == {"baseline", "ec1"} and all(0 <= plans["uncalibrated"]["violation_rate"] <= 1
                                                           for plans in pull["sim"].values())
    assert "Force-limited pulling</h2>" in (repo / "reports/index.html").read_text()
    # real plans: calibrated where train_real calibrated the runs (n_EC 1 of the stitch split), each with the range guard
    real_plans = pull["real"]["ec_curve"]
    assert {"uncalibrated", "alpha0.05", "alpha0.05_guarded"} <= set(real_plans["nec1"])
    assert set(real_plans["nec0"]) == {"uncalibrated", "uncalibrated_guarded"}
    assert set(pull["real"]["monotone cubic"]["nec1"]) == set(real_plans["nec1"])
    # each seed's margins calibrated on the out-of-fold forecasts of both runs of its variant (1 validation and
    # 1 test textile each), less those of the seed's own test textile: 2 or 3 pulls (the other run may validate on it)
    calibration = json.loads((repo / "reports/pull_detail.json").read_text())["calibration"]
    tested = {variant: {seed: {f"k{k:g}" for k in json.loads((repo / f"results/train_sim/{variant}/{seed}.json").read_text())["test_ks"]}
                        for seed in ("0", "1")} for variant in ("baseline", "ec1")}
    for variant, by_seed in calibration.items():
        assert set(by_seed) == {"0", "1"}
        for seed, pulls in by_seed.items():
            assert 2 <= len(pulls) <= 3 and not {p["textile"] for p in pulls} & tested[variant][seed]

    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    lock_md5 = {out["path"]: out["md5"] for stage in lock.values() for out in stage.get("outs", [])}
    client = MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    for experiment, names in (("sim-force-forecasting", {"baseline-seed0", "baseline-seed1", "ec1-seed0", "ec1-seed1"}),
                              ("real-force-forecasting", {f"stitch-{m}-nec{n}-seed{s}" for m in ("mlp", "ec_curve")
                                                          for n in (0, 1) for s in (0,)})):
        runs = client.search_runs([client.get_experiment_by_name(experiment).experiment_id],
                                  filter_string="tags.superseded = 'false'")
        runs = [r for r in runs if r.data.tags.get("summary") != "true"]  # the variants' summaries: below
        assert {r.info.run_name for r in runs} == names
        for run in runs:
            assert run.info.status == "FINISHED" and run.data.tags["git_commit"]
            assert all(math.isfinite(v) for v in run.data.metrics.values())
            # each run names the data version it read: dvc.lock's md5 of that output
            assert {(d.dataset.name, d.dataset.digest) for d in run.inputs.dataset_inputs} == \
                   {(path, lock_md5[path]) for path in DATASET_OF[experiment]}
            # and the other way: the run's record under results/ names this run (no id: by name and inputs key)
            tags = run.data.tags
            record = (f"train_sim/{tags['variant']}/{tags['seed']}" if experiment.startswith("sim")
                      else f"train_real/{tags['split']}/{tags['model']}/{tags['n_ec']}/{tags['seed']}")
            written = json.loads((repo / f"results/mlflow_runs/{record}.json").read_text())
            assert written == {"experiment": experiment, "run_name": run.info.run_name, "inputs_key": tags["inputs_key"]}
            assert mlflow_runs.find_run(client, written).info.run_id == run.info.run_id


def dvc_manifest(repo: Path, output: str) -> dict[str, str]:
    """{relative path: md5} of a DVC-cached directory output, from its manifest in the cache."""
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    digest = next(o["md5"] for stage in lock.values() for o in stage.get("outs", []) if o["path"] == output)
    entries = json.loads((repo / ".dvc/cache/files/md5" / digest[:2] / digest[2:]).read_text())
    return {entry["relpath"]: entry["md5"] for entry in entries}


def test_every_run_is_one_ready_logged_model_of_its_dvc_weights_and_each_variant_has_a_summary(pipeline):
    from mlflow.entities import LoggedModelStatus

    repo, _, _ = pipeline
    client = MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    lock_md5 = {out["path"]: out["md5"] for stage in lock.values() for out in stage.get("outs", [])}
    for stage, weights_dir, dataset in (("train_sim", "data/models/sim", "data/sim/episodes"),
                                        ("train_real", "data/models/real", "data/real/dataset.h5")):
        manifest, records = dvc_manifest(repo, weights_dir), repo / "results/mlflow_runs" / stage
        for record in sorted(records.rglob("*.json")):
            run = mlflow_runs.find_run(client, json.loads(record.read_text()))
            (found,) = client.search_logged_models([run.info.experiment_id],
                                                   filter_string=f"source_run_id = '{run.info.run_id}'")
            model = client.get_logged_model(found.model_id)
            relative = str(record.relative_to(records).with_suffix(".pt"))
            assert model.status == LoggedModelStatus.READY and model.tags["weights"] == f"{weights_dir}/{relative}"
            assert model.tags["weights_md5"] == manifest[relative] == md5(repo / weights_dir / relative)
            assert model.tags["git_commit"] == run.data.tags["git_commit"] and model.tags["seed"] == run.data.tags["seed"]
            linked = {m.key: m.value for m in model.metrics}
            assert linked == {k: v for k, v in run.data.metrics.items() if k.startswith("test/")}
            assert {(m.dataset_name, m.dataset_digest) for m in model.metrics} == {(dataset, lock_md5[dataset])}
            if stage == "train_real":
                declared = json.loads((repo / "metrics" / stage / record.relative_to(records)).read_text())
                assert {f"test/{k}": v for k, v in declared.items()} == {f"test/{k}": linked[f"test/{k}"] for k in declared}
            logged = json.loads((repo / "results/logged_models" / stage / record.relative_to(records)).read_text())
            assert logged == {"experiment": mlflow_runs.STAGE_EXPERIMENTS[stage],
                              "run_name": run.info.run_name, "weights": f"{weights_dir}/{relative}",
                              "weights_md5": manifest[relative]}
    assert list(client.search_registered_models()) == []  # make repro registers nothing: promote does
    for experiment, groups in (("sim-force-forecasting", {"baseline", "ec1"}),
                               ("real-force-forecasting", {f"stitch-{m}-nec{n}" for m in ("mlp", "ec_curve") for n in (0, 1)})):
        summaries = client.search_runs([client.get_experiment_by_name(experiment).experiment_id],
                                       filter_string="tags.summary = 'true' and tags.superseded = 'false'")
        assert {r.info.run_name for r in summaries} == {f"summary-{g}" for g in groups}
        assert all(r.data.metrics["test/force_mse_ci_low"] <= r.data.metrics["test/force_mse"]
                   <= r.data.metrics["test/force_mse_ci_high"] for r in summaries)


QUIET_LOAD = """
import json, sys, warnings
import mlflow.pyfunc
import numpy as np
from elastic_context.data.sim_graphs import load_textile
from elastic_context.registry.forecasts import sim_example
episode = load_textile(sys.argv[1])
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")  # every warning recorded, MLflow's UserWarnings included
    model = mlflow.pyfunc.load_model("models:/elastic-context-sim-ec1@champion")
    forces = model.predict(sim_example(episode, "ec1"))
print(json.dumps({"warnings": [str(w.message) for w in caught if issubclass(w.category, UserWarning)],
                  "forces": np.asarray(forces).tolist()}))
"""


def test_a_promoted_model_served_by_mlflow_answers_with_the_projects_own_forecast(pipeline):
    """`elastic-context promote`, then `mlflow models serve -m models:/…@champion --env-manager local`,
    pickle refused: POST /invocations gives the rollout the project's own code computes."""
    from elastic_context.data.sim_graphs import load_textile
    from elastic_context.registry.forecasts import sim_example
    from elastic_context.training.sim import load_model, rollout

    repo, directory, _ = pipeline
    assert "is now @champion" in sh(repo, "elastic-context", "promote", "sim", "ec1", stdout_only=True)
    client = MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    version = client.get_model_version_by_alias("elastic-context-sim-ec1", "champion")
    module, payload = load_model(repo / version.tags["weights"])
    episode = load_textile(repo / f"data/sim/episodes/k{payload['test_ks'][0]:g}.h5")
    request = {"inputs": {k: v.tolist() for k, v in sim_example(episode, "ec1").items()}}
    # loaded as a user's notebook would (its own process: no tracking URI of this one's changes), it says nothing
    episode_file = repo / f"data/sim/episodes/k{payload['test_ks'][0]:g}.h5"
    loaded = json.loads(sh(repo, sys.executable, "-c", QUIET_LOAD, str(episode_file), stdout_only=True).splitlines()[-1])
    assert loaded["warnings"] == []
    assert loaded["forces"] == rollout(module, episode, "ec1")[1].tolist()
    port, log = free_port(), directory / "models-serve.log"
    env = {**environment(repo), "MLFLOW_ALLOW_PICKLE_DESERIALIZATION": "false"}
    process = start([str(Path(sys.executable).parent / "mlflow"), "models", "serve", "-m",
                     "models:/elastic-context-sim-ec1@champion", "--env-manager", "local", "-h", "127.0.0.1",
                     "-p", str(port)], log, cwd=repo, env=env)
    try:
        wait_until_healthy(f"http://127.0.0.1:{port}/ping", process, log, timeout_s=180)
        posted = urllib.request.Request(f"http://127.0.0.1:{port}/invocations", data=json.dumps(request).encode(),
                                        headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(posted, timeout=60) as response:
            served = json.loads(response.read())["predictions"]
    finally:
        stop(process)
    assert served == rollout(module, episode, "ec1")[1].tolist()


def test_second_repro_does_nothing_and_a_forced_rerun_gives_identical_metrics(pipeline):
    repo, _, _ = pipeline
    assert UP_TO_DATE in sh(repo, "dvc", "repro")
    outputs = ("metrics/train_sim/ec1/0.json", "results/train_sim/ec1/0.json", "results/train_sim_forecasts/ec1/0.csv",
               "data/models/sim/ec1/0.pt")
    before = {name: md5(repo / name) for name in outputs}
    record = repo / "results/mlflow_runs/train_sim/ec1/0.json"
    written = record.read_text()
    record.unlink()  # docs/experiments.md: how to retrain one run
    retrained = sh(repo, "dvc", "repro", "--force-downstream")
    assert "train_sim: 1 of 4 run(s) to train" in retrained
    assert {name: md5(repo / name) for name in outputs} == before and record.read_text() == written
    # the retrained run is a new MLflow run with the same record: the stages that log into the runs
    # rerun only because they were told to, and give it its model (the other runs keep theirs)
    assert "train_sim 1 model(s) logged, 3 kept" in retrained and "Running stage 'pull'" in retrained
    assert UP_TO_DATE in sh(repo, "dvc", "status")


def test_a_deleted_episode_is_simulated_again_to_the_same_bytes_and_nothing_after_it_reruns(pipeline):
    repo, _, _ = pipeline
    lock = (repo / "dvc.lock").read_text()
    episode = episode_files(repo)[0]
    before = md5(episode)
    episode.unlink()
    log = sh(repo, "dvc", "repro")
    assert "simulate: 4 textiles (3 reused)" in log and md5(episode) == before
    assert "Running stage 'train_sim'" not in log and "Running stage 'pull'" not in log
    assert (repo / "dvc.lock").read_text() == lock and UP_TO_DATE in sh(repo, "dvc", "status")


def test_the_studies_that_read_a_pipelines_outputs_run_on_the_tiny_one(pipeline, tmp_path):
    """studies/sim_calibration_schemes, table1_repetition and sim_to_real_paper (on 4 of the paper
    profile's k), each by its README's command, on the tiny pipeline's outputs (the same run on both sides). sim_calibration_repetitions needs a run at
    α = 2.5 % (its README): tests/test_sim_calibration_repetitions.py runs its code on hand-made details."""
    repo, _, _ = pipeline
    detail = str(repo / "reports/pull_detail.json")
    done = study("studies.sim_calibration_schemes", "--inner-cv", detail, "--cross", detail,
                 "--markdown", str(tmp_path / "schemes.md"))
    assert done.returncode == 0, done.stderr[-3000:]
    table = (tmp_path / "schemes.md").read_text().splitlines()
    assert table[0].startswith("| variant | plan |") and len(table) >= 2 + 2  # a row per variant and plan at least
    done = study("studies.table1_repetition", "--reports", str(repo / "reports"), "--into", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "table1_seeds5-9.md").read_text().startswith("#")
    done = study("studies.sim_to_real_paper", "--jobs", "2", "--params", str(repo / "params.yaml"), "--k", "20", "53", "86",
                 "119", "--dataset", str(repo / "data/real/dataset.h5"), "--real-models", str(repo / "data/models/real"),
                 "--real-results", str(repo / "results/train_real"), "--stretches", str(tmp_path / "stretches.jsonl"),
                 "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    assert len((tmp_path / "stretches.jsonl").read_text().splitlines()) == 4
    paper = json.loads((tmp_path / "sim_to_real_paper.json").read_text())
    assert len(paper["sim_textiles"]) == 4 and set(paper["models"]) == {"mlp", "ec_curve"}
    assert (tmp_path / "sim_to_real_paper_mse_vs_nec.png").stat().st_size > 1000
    assert (tmp_path / "table1_seeds5-9_forecasts.png").read_bytes() == (repo / "reports/figures/sim_forecasts.png").read_bytes()


def test_a_params_edit_makes_stale_exactly_the_stages_that_read_it(pipeline):
    """A new seed: train_sim (and the pull and report stages); a run's lr: train_real and sim_to_real (whose
    sim-trained runs follow train_real's recipe); a pull key: the pull stage alone; how many processes train at
    once: nothing (no result depends on it)."""
    repo, _, _ = pipeline
    original = (repo / "params.yaml").read_text()

    def stale_after(edit) -> set[str]:
        params = yaml.safe_load(original)
        edit(params)
        (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        try:
            return set(json.loads(sh(repo, "dvc", "status", "--json", stdout_only=True) or "{}"))
        finally:
            (repo / "params.yaml").write_text(original)

    seeds = yaml.safe_load(original)["train_sim"]["seeds"]
    assert stale_after(lambda p: p["train_sim"].update(seeds=[*seeds, max(seeds) + 1])) == {"train_sim", "pull", "report"}
    assert stale_after(lambda p: p["train_real"].update(lr=p["train_real"]["lr"] * 2)) == {"train_real", "sim_to_real"}
    assert stale_after(lambda p: p["pull"].update(alphas=[0.2])) == {"pull"}
    assert stale_after(lambda p: p["train_real"].update(workers=p["train_real"]["workers"] + 1)) == set()
    assert UP_TO_DATE in sh(repo, "dvc", "status")


def test_a_report_only_edit_leaves_every_training_stage_up_to_date(pipeline):
    """The layers point one way: a module that only the reports read (their words, their tests) stales
    the report-side stages alone, and no training run is retrained for it."""
    repo, _, _ = pipeline

    def stale_after(module: str) -> set[str]:
        path = repo / "src" / "elastic_context" / module
        original = path.read_text()
        path.write_text(original + "\n# an edit\n")
        try:
            return set(json.loads(sh(repo, "dvc", "status", "--json", stdout_only=True) or "{}"))
        finally:
            path.write_text(original)

    assert stale_after("stats/comparisons.py") == {"report"}
    assert stale_after("reports/glance.py") == {"report"}
    assert stale_after("reports/words.py") == {"pull", "sim_to_real", "report"}
    assert stale_after("reports/real.py") == {"sim_to_real", "report"}
    assert stale_after("reports/pulling.py") == {"pull"}
    assert stale_after("reports/sim_to_real.py") == {"sim_to_real"}
    assert stale_after("stats/verdicts.py") == {"log_models", "pull", "sim_to_real", "report"}
    assert UP_TO_DATE in sh(repo, "dvc", "status")


def test_an_edit_retrains_exactly_the_runs_that_read_it_and_undoing_it_restores_every_output(pipeline):
    """A new train_sim seed trains that seed's runs only, a new n_EC value its train_real runs only; with the edit
    undone, the stages drop those runs' files and retrain nothing, and every output is as before."""
    repo, _, _ = pipeline
    original = (repo / "params.yaml").read_text()
    records = {p: p.read_text() for p in (repo / "results/mlflow_runs").rglob("*.json")}
    params = yaml.safe_load(original)
    params["train_sim"]["seeds"] = [*params["train_sim"]["seeds"], max(params["train_sim"]["seeds"]) + 1]
    params["train_real"]["n_ec"] = [*params["train_real"]["n_ec"], max(params["train_real"]["n_ec"]) + 1]
    try:
        (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        log = sh(repo, "dvc", "repro", "train_sim", "train_real")
        assert "train_sim: 2 of 6 run(s) to train" in log and "train_real: 2 of 6 run(s) to train" in log
        assert all(path.read_text() == text for path, text in records.items())  # the other runs kept their records
    finally:
        (repo / "params.yaml").write_text(original)
    log = sh(repo, "dvc", "repro", "train_sim", "train_real")
    assert "train_sim: 0 of 4 run(s) to train" in log and "train_real: 0 of 4 run(s) to train" in log
    assert {p: p.read_text() for p in (repo / "results/mlflow_runs").rglob("*.json")} == records
    assert UP_TO_DATE in sh(repo, "dvc", "status")


def test_a_params_typo_through_make_stops_before_dvc_with_one_line_and_changes_no_file(pipeline):
    repo, _, _ = pipeline
    if not (repo / ".venv").exists():
        (repo / ".venv").symlink_to(Path(sys.executable).parents[1])  # `make` finds this environment's tools
    outputs = [p for top in ("metrics", "results", "data/models", "reports") for p in sorted((repo / top).rglob("*"))
               if p.is_file()]
    before = {p: md5(p) for p in outputs}
    original = (repo / "params.yaml").read_text()
    params = yaml.safe_load(original)
    params["train_sim"]["epochs"] = "x"
    try:
        (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        for target in (["repro"], ["exp"]):
            done = subprocess.run(["make", *target, "STAMP="], cwd=repo, env=environment(repo), capture_output=True,
                                  text=True, timeout=120)
            assert done.returncode != 0 and "error: train_sim.epochs: 'x' is not allowed" in done.stderr, done.stderr
            assert [line for line in done.stderr.splitlines() if "error" in line.lower() and "make" not in line] == [
                "error: train_sim.epochs: 'x' is not allowed; allowed: an integer"]
    finally:
        (repo / "params.yaml").write_text(original)
    done = subprocess.run(["make", "exp", "STAMP=", "SET=train_real.lr=-1"], cwd=repo, env=environment(repo),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "error: train_real.lr: -1.0 is not allowed" in done.stderr, done.stderr
    assert {p: md5(p) for p in outputs} == before and all(p.is_file() for p in outputs)
    assert UP_TO_DATE in sh(repo, "dvc", "status")


def md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def test_team_mate_gets_the_exact_data_and_results_through_the_remote(pipeline):
    repo, directory, _ = pipeline
    commit(repo, "results of the tiny profile")
    sh(repo, "dvc", "push")
    clone = directory / "team-mate"
    sh(directory, "git", "clone", "-q", str(repo), str(clone))
    sh(clone, "dvc", "pull")
    assert UP_TO_DATE in sh(clone, "dvc", "status")
    assert UP_TO_DATE in sh(clone, "dvc", "repro")
    for relative in ("data/real/dataset.h5", "data/models/sim/ec1/0.pt", "reports/table1.json", "metrics/train_real/stitch/ec_curve/1/0.json"):
        assert md5(clone / relative) == md5(repo / relative), relative
    with h5py.File(clone / "data/sim/episodes/k20.h5", "r") as handle:
        assert handle.attrs["config_hash"]


S3_ENV = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1"}
OBJECT_TRANSFER = rb"(PUT|GET) /[^ ]*/files/md5/[^ ]* HTTP/1\.1"  # one cache object uploaded or downloaded


@pytest.fixture(scope="module")
def s3_server(tmp_path_factory):
    """moto's S3 server on 127.0.0.1 (a real HTTP S3 API, in memory); its endpoint URL."""
    import boto3

    log = tmp_path_factory.mktemp("moto") / "moto.log"
    port = free_port()
    process = start([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)], log,
                    env={**os.environ, **S3_ENV})
    endpoint = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(f"{endpoint}/moto-api/", process, log)
        client = boto3.client("s3", endpoint_url=endpoint, **{k.lower(): v for k, v in S3_ENV.items()
                                                            if k != "AWS_DEFAULT_REGION"}, region_name="us-east-1")
        for bucket in ("team", "interrupted"):
            client.create_bucket(Bucket=bucket)
        yield endpoint, client, port
    finally:
        stop(process)


def add_s3_remote(repo: Path, name: str, bucket: str, endpoint: str) -> None:
    """docs/data.md's S3 remote commands, with the test server in place of a real bucket."""
    sh(repo, "dvc", "remote", "add", "-f", name, f"s3://{bucket}/elastic-context")
    sh(repo, "dvc", "remote", "modify", name, "endpointurl", endpoint)
    sh(repo, "dvc", "remote", "modify", "--local", name, "access_key_id", S3_ENV["AWS_ACCESS_KEY_ID"])
    sh(repo, "dvc", "remote", "modify", "--local", name, "secret_access_key", S3_ENV["AWS_SECRET_ACCESS_KEY"])


def cached_objects(client, bucket: str) -> set[str]:
    listed = client.get_paginator("list_objects_v2").paginate(Bucket=bucket)
    return {item["Key"] for page in listed for item in page.get("Contents", [])}


def killed_at(repo: Path, proxy, command: list[str], after: int) -> int:
    """Run `command` with the proxy set to kill it (-9, its whole process group) at the `after`-th
    object transfer; its exit status."""
    process = subprocess.Popen(command, cwd=repo, env=environment(repo), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    proxy.seen, proxy.after = 0, after
    proxy.interrupt = lambda: os.killpg(process.pid, signal.SIGKILL)
    try:
        return process.wait(timeout=300)
    finally:
        proxy.after = None


def test_team_mate_gets_the_exact_data_through_an_s3_server_and_has_nothing_to_rerun(pipeline, s3_server):
    repo, directory, _ = pipeline
    endpoint, client, _ = s3_server
    add_s3_remote(repo, "s3team", "team", endpoint)
    commit(repo, "an S3 remote")
    sh(repo, "dvc", "push", "-r", "s3team")
    assert len(cached_objects(client, "team")) >= 10
    clone = directory / "s3-team-mate"
    sh(directory, "git", "clone", "-q", str(repo), str(clone))
    add_s3_remote(clone, "s3team", "team", endpoint)  # credentials stay out of git: each clone sets its own
    sh(clone, "dvc", "pull", "-r", "s3team")
    assert UP_TO_DATE in sh(clone, "dvc", "status")
    assert UP_TO_DATE in sh(clone, "dvc", "repro")
    for relative in ("data/real/dataset.h5", "data/models/sim/ec1/0.pt", "data/sim/episodes/k20.h5"):
        assert md5(clone / relative) == md5(repo / relative), relative


def test_a_push_or_pull_killed_mid_transfer_loses_nothing_when_rerun(pipeline, s3_server):
    """kill -9 at the 3rd object of a push, and of a pull into a fresh clone: the rerun completes,
    the remote holds every object once, and the clone's data equals the original, byte for byte."""
    from servers import InterruptingProxy

    repo, directory, _ = pipeline
    endpoint, client, port = s3_server
    proxy = InterruptingProxy(port, OBJECT_TRANSFER)
    try:
        via_proxy = f"http://127.0.0.1:{proxy.port}"
        add_s3_remote(repo, "interrupted", "interrupted", via_proxy)
        commit(repo, "a remote behind an interrupting proxy")
        assert killed_at(repo, proxy, ["dvc", "push", "-r", "interrupted", "-j", "1"], after=3) == -signal.SIGKILL
        partial = cached_objects(client, "interrupted")
        sh(repo, "dvc", "push", "-r", "interrupted")
        complete = cached_objects(client, "interrupted")
        assert len(partial) < len(complete) and partial <= complete
        assert complete == cached_objects(client, "team")  # the same objects as an uninterrupted push
        assert "in sync" in sh(repo, "dvc", "status", "--cloud", "-r", "interrupted")

        clone = directory / "interrupted-team-mate"
        sh(directory, "git", "clone", "-q", str(repo), str(clone))
        add_s3_remote(clone, "interrupted", "interrupted", via_proxy)
        assert killed_at(clone, proxy, ["dvc", "pull", "-r", "interrupted", "-j", "1"], after=3) == -signal.SIGKILL
        # killed while DVC fetched the directories' manifests, the first rerun may trust the killed run's cached
        # index and miss them (treeverse/dvc#9785); it says so in one error, and the next pull completes
        rerun = subprocess.run(["dvc", "pull", "-r", "interrupted"], cwd=clone, env=environment(clone),
                               capture_output=True, text=True, timeout=300)
        if rerun.returncode != 0:
            assert "Checkout failed for following targets" in rerun.stderr, rerun.stderr[-2000:]
            sh(clone, "dvc", "pull", "-r", "interrupted")
        assert UP_TO_DATE in sh(clone, "dvc", "status")
        for relative in ("data/real/dataset.h5", "data/models/sim/ec1/0.pt", "data/sim/episodes/k20.h5",
                         "data/models/real/stitch/mlp/1/0.pt"):
            assert md5(clone / relative) == md5(repo / relative), relative
    finally:
        proxy.close()


SWEEP = {"epochs2": "train_sim.epochs=2", "real-epochs500": "train_real.epochs=500"}


@pytest.fixture(scope="module")
def sweep(pipeline):
    """Two experiments queued with plain `dvc exp run --queue -S …` on the project's own params (the
    recordings' default path included), run two at a time against the default SQLite store."""
    repo, _, _ = pipeline
    for name, value in SWEEP.items():
        sh(repo, "dvc", "exp", "run", "--queue", "-n", name, "-S", value)
    started = sh(repo, "dvc", "queue", "start", "-j", "2", tracking_uri=False)
    states = wait_until_done(repo, timeout_s=500)
    status = sh(repo, "dvc", "queue", "status")
    logs = started + "".join(sh(repo, "dvc", "queue", "logs", name) for name in SWEEP)
    assert status.count("Success") == 2, status + logs[-4000:]
    assert states == ["Success", "Success"], states  # what the wait read is what the command says
    assert "database is locked" not in logs

    results = {}
    for baseline in json.loads(sh(repo, "dvc", "exp", "show", "--json", stdout_only=True)):
        for experiment in baseline.get("experiments") or []:
            for rev in experiment["revs"]:
                data = rev["data"]
                params = data["params"]["params.yaml"]["data"]
                results[rev["name"]] = {"sim_epochs": params["train_sim"]["epochs"],
                                        "real_epochs": params["train_real"]["epochs"],
                                        "ec1": data["metrics"]["reports/table1.json"]["data"]["force_mse"]["ec1"]}
    return results


def test_queued_experiments_run_two_at_a_time_and_their_runs_reach_the_projects_store(pipeline, sweep):
    repo, _, _ = pipeline
    results = sweep
    assert {name: (r["sim_epochs"], r["real_epochs"]) for name, r in results.items()} == {
        "epochs2": (2, 100), "real-epochs500": (3, 500)}
    assert all(math.isfinite(r["ec1"]) and r["ec1"] > 0 for r in results.values())

    client = MlflowClient(tracking_uri=f"sqlite:///{repo / 'mlflow.db'}")
    sim_id = client.get_experiment_by_name("sim-force-forecasting").experiment_id
    real_id = client.get_experiment_by_name("real-force-forecasting").experiment_id
    runs = client.search_runs([sim_id], filter_string="tags.dvc_exp_name = 'epochs2'")
    assert sorted(r.info.run_name for r in runs if r.data.tags.get("summary") == "true") == ["summary-baseline",
                                                                                            "summary-ec1"]
    training_runs = lambda experiment_id, exp: [  # noqa: E731 — its variants' summary runs aside
        r for r in client.search_runs([experiment_id], filter_string=f"tags.dvc_exp_name = '{exp}'")
        if r.data.tags.get("summary") != "true"]
    sim_runs = training_runs(sim_id, "epochs2")
    assert sorted(r.info.run_name for r in sim_runs) == ["baseline-seed0", "baseline-seed1", "ec1-seed0", "ec1-seed1"]
    assert all(r.data.params["epochs"] == "2" and r.data.tags["superseded"] == "false" for r in sim_runs)
    real_runs = training_runs(real_id, "real-epochs500")
    assert len(real_runs) == 4 == len({r.info.run_name for r in real_runs})  # every run landed once
    assert all(r.data.params["epochs"] == "500" and r.info.status == "FINISHED" for r in real_runs)
    # each experiment trained only what its change made stale
    assert client.search_runs([real_id], filter_string="tags.dvc_exp_name = 'epochs2'") == []
    assert client.search_runs([sim_id], filter_string="tags.dvc_exp_name = 'real-epochs500'") == []
    assert not list((repo / ".dvc/tmp/exps").glob("tmp*/mlflow.db"))  # no store left in a temporary copy
    # README: from a `dvc exp show` row to its MLflow runs
    listed = sh(repo, sys.executable, "-m", "elastic_context", "runs", "--exp", "epochs2", stdout_only=True)
    assert {line.split("\t")[1] for line in listed.splitlines()} == {"baseline-seed0", "baseline-seed1", "ec1-seed0",
                                                                       "ec1-seed1", "summary-baseline", "summary-ec1"}


def documented_comparison_commands() -> list[str]:
    guide = (ROOT / "docs/experiments.md").read_text()
    block = guide.split("<!-- comparison commands:", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.startswith("dvc ")]


def flat_keys(tree: dict, prefix: str = "", with_value: bool = False) -> set[str]:
    """The dotted names of a metrics file's leaves (`with_value`: only those that hold a value, not null)."""
    keys = set()
    for key, value in tree.items():
        if isinstance(value, dict):
            keys |= flat_keys(value, f"{prefix}{key}.", with_value)
        elif value is not None or not with_value:
            keys.add(f"{prefix}{key}")
    return keys


def test_documented_comparison_commands_print_readable_tables_at_120_columns(pipeline, sweep):
    repo, _, _ = pipeline
    commands = documented_comparison_commands()
    assert len(commands) >= 5 and any("metrics diff" in c for c in commands)
    for command in commands:
        command = command.replace("<rev-a>", "epochs2").replace("<rev-b>", "real-epochs500")
        completed = subprocess.run(["bash", "-c", command], cwd=repo, env={**environment(repo), "COLUMNS": "120"},
                                   capture_output=True, text=True, timeout=120)
        assert completed.returncode == 0, f"{command}: {completed.stderr[-2000:]}"
        lines = [line for line in completed.stdout.splitlines() if line.strip()]
        assert lines and "…" not in completed.stdout, f"{command}: a collapsed column\n{completed.stdout}"
        assert max(map(len, lines)) <= 120, f"{command}: wider than 120 columns\n{completed.stdout}"
        if command.startswith("dvc exp show"):
            header = next(line for line in lines if "Experiment" in line).split()
            keep = command.split("--keep '")[1].split("'")[0].removeprefix("Experiment|")
            # the columns the tiny profile has: a p that too few textiles cannot bring below α is null, no column
            declared = set().union(*(flat_keys(json.loads((repo / f"reports/{name}.json").read_text()), with_value=True)
                                     for name in ("table1", "real_nec")))
            expected = any(re.search(keep, name) for name in declared)
            assert header[0] == "Experiment" and bool(header[1:]) == expected, command
            assert all(re.search(keep, name) for name in header[1:]), command
            assert "epochs2" in completed.stdout and "real-epochs500" in completed.stdout
        elif command.startswith("dvc metrics show"):
            files = list((repo / command.split()[3]).rglob("*.json"))
            declared = set().union(*(flat_keys(json.loads(p.read_text())) for p in files))
            assert set(lines[0].split()) == {"Path"} | declared and len(lines) == 1 + len(files), command
        else:  # metrics diff: one row per changed metric, named as in the declared files
            assert lines[0].split() == ["Path", "Metric", "epochs2", "real-epochs500", "Change"], command
            names = {line.split()[1] for line in lines[1:]}
            reported = set().union(*(flat_keys(json.loads((repo / f"reports/{name}.json").read_text()))
                                     for name in ("table1", "real_nec")))
            assert names and names <= reported, names
            assert "force_mse.ec1" in names and any(name.startswith("ec_curve_mse") for name in names), names


def documented_cluster_steps() -> list[str]:
    """The commands of docs/cluster.md's first block (its step-by-step guide), without their comments."""
    section = (ROOT / "docs/cluster.md").read_text().split("# Running on a cluster", 1)[1]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip() and not line.startswith("#")]


def on_this_machine(step: str, port: int, certificates: Path) -> str:
    """A docs/cluster.md step for a one-machine cluster: the head node is 127.0.0.1, 2 workers, the
    certificates in `certificates`."""
    step = step.replace("--host 0.0.0.0", "--host 127.0.0.1").replace("--host head", "--host 127.0.0.1")
    step = step.replace("tls://head:", "tls://127.0.0.1:").replace("~/.cache/elastic-context/tls", str(certificates))
    return re.sub(r"--nworkers \d+", "--nworkers 2", step.replace("8786", str(port)))


def test_documented_cluster_steps_simulate_and_train_on_two_workers_bit_identically(pipeline, tmp_path):
    """docs/cluster.md's guide, step by step, in a copy of the tiny project without its episodes
    and training outputs: the textiles simulate and the runs train on the workers, in parallel, and
    give the local pipeline's files exactly, so exactly that the stages after them find their inputs
    unchanged and stay up to date (log_models, whose output is per store, logs the copy's new one)."""
    repo, _, _ = pipeline
    copy = repo.parent / "cluster-project"  # beside the project: real.source_dir is relative
    shutil.rmtree(copy, ignore_errors=True)
    for relative in project_files():
        (copy / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(repo / relative, copy / relative)
    # simulate and the training stages rerun; load_real and the stages after training stay up to date
    for relative in ("params.yaml", "dvc.lock", "data/real", "reports", "results/sim_to_real.json"):
        if (repo / relative).is_dir():
            shutil.copytree(repo / relative, copy / relative, dirs_exist_ok=True)
        else:
            (copy / relative).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(repo / relative, copy / relative)
    # and their DVC-cached outputs in the copy's cache, as `dvc pull` leaves them (DVC reruns a stage
    # whose outputs are not in its cache)
    kept, lock = {"load_real", "pull", "sim_to_real", "report"}, yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    for out in (out for stage in sorted(kept) for out in lock[stage].get("outs", [])):
        cached = Path(".dvc/cache/files/md5", out["md5"][:2], out["md5"][2:])
        if (repo / cached).is_file():
            (copy / cached).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(repo / cached, copy / cached)
    (copy / ".venv").symlink_to(Path(sys.executable).parents[1])
    sh(copy, "git", "init", "-q", "-b", "main")
    commit(copy, "the tiny profile, trained on a cluster")

    steps = documented_cluster_steps()
    assert steps[0].startswith(".venv/bin/elastic-context cluster-certs ")
    assert [step.split()[:2] for step in steps[1:3]] == [["dask", "scheduler"], ["PYTHONPATH=src", ".venv/bin/dask"]]
    assert steps[3].startswith("export ") and steps[4:] == ["make repro"]
    port, certificates = free_port(), tmp_path / "tls"
    env = environment(copy)
    env.pop(compute.SCHEDULER_ENV, None)
    subprocess.run(["bash", "-c", on_this_machine(steps[0], port, certificates)], cwd=copy, env=env, check=True)
    processes = [start(["bash", "-c", on_this_machine(step, port, certificates)], tmp_path / f"{name}.log", cwd=copy,
                       env=env) for name, step in (("scheduler", steps[1]), ("workers", steps[2]))]
    try:
        exported = dict(pair.split("=", 1) for pair in on_this_machine(steps[3], port, certificates).split()[1:])
        value = exported[compute.SCHEDULER_ENV]
        assert value.startswith("tls://") and exported[dask_tls.TLS_DIR_ENV] == str(certificates)
        from distributed import Client

        with Client(value, timeout=60, security=dask_tls.security(certificates)) as client:
            client.wait_for_workers(2, timeout=90)
        # the install stamp is the venv's, which this test shares (`make` checks it, here unchanged)
        completed = subprocess.run(["make", "repro", "STAMP="], cwd=copy, env={**env, **exported}, capture_output=True,
                                   text=True, timeout=900)
        log = completed.stdout + completed.stderr
        assert completed.returncode == 0, log[-4000:]
        # its last screen is the run's own glance, as reports/glance.json holds it (make's own lines aside: under
        # `make test` this make is a sub-make, which names the directories it enters and leaves)
        said = "".join(line for line in completed.stdout.splitlines(keepends=True) if not line.startswith("make["))
        assert said.endswith(glance.terminal(json.loads((copy / "reports/glance.json").read_text())))
    finally:
        for process in processes:
            stop(process)
    assert all(process.poll() is not None for process in processes)
    assert f"simulate: 4 textile(s) on Dask scheduler {value} (2 workers)" in log
    assert f"train_sim: 4 run(s) on Dask scheduler {value} (2 workers)" in log
    assert f"train_real: 4 run(s) on Dask scheduler {value} (2 workers)" in log
    assert [stage for stage in sorted(kept) if f"Running stage '{stage}'" in log] == []
    assert "Running stage 'log_models'" in log

    episodes = [p.relative_to(repo) for p in episode_files(repo)]
    assert len(episodes) == 4 and [p.relative_to(copy) for p in episode_files(copy)] == episodes
    assert {str(p): md5(copy / p) for p in episodes} == {str(p): md5(repo / p) for p in episodes}  # the same bytes
    produced = [p.relative_to(repo) for top in ("metrics", "results", "data/models") for p in (repo / top).rglob("*")
                if p.is_file() and p.suffix in (".json", ".csv", ".pt")]
    # 8 runs' metrics and results, 4 rollout CSVs, 8 models, records, logged, and the sim_to_real record
    assert len(produced) == 8 + 8 + 4 + 8 + 8 + 8 + 1
    assert {str(p): md5(copy / p) for p in produced} == {str(p): md5(repo / p) for p in produced}
    # a second fresh directory, the same machine: every DVC output is the same bytes, and what differs is only
    # what docs/reliability.md declares variable, and the glance, which names the commit it was made at (this
    # copy is a repository of its own: another commit)
    named_commit = {"reports/glance.md", "reports/glance.json", "reports/index.html"}
    lock_md5 = lambda root: {out["path"]: out["md5"] for stage in yaml.safe_load((root / "dvc.lock").read_text())["stages"].values()  # noqa: E731
                             for out in stage.get("outs", []) if out["path"] not in named_commit}
    assert lock_md5(copy) == lock_md5(repo)
    differences = compare_outputs.compare(compare_outputs.digests(repo), compare_outputs.digests(copy))
    assert set(differences["changed"]) <= named_commit | {"dvc.lock"}
    assert differences["only_before"] == differences["only_after"] == []
    assert compare_outputs.variable_in(copy) == ["data/sim/timings.json"]
    records = [json.loads(p.read_text()) for p in (copy / "results/mlflow_runs").rglob("*.json")]
    assert len(records) == 8

    # every run trained on one of the 2 workers (which one is the scheduler's choice: with the tiny
    # profile's sub-second runs it may keep a whole matrix on one), timed by its own training
    client = MlflowClient(tracking_uri=f"sqlite:///{copy / 'mlflow.db'}")
    runs = [run for experiment in ("sim-force-forecasting", "real-force-forecasting")
            for run in client.search_runs([client.get_experiment_by_name(experiment).experiment_id])
            if run.data.tags.get("summary") != "true"]  # the variants' summaries are not trained
    workers = {run.data.tags["ran_on"] for run in runs}
    assert len(runs) == 8 and 1 <= len(workers) <= 2 and all(w.startswith("dask worker tls://127.0.0.1:") for w in workers)
    assert all(0 < run.info.end_time - run.info.start_time for run in runs)
    assert {mlflow_runs.find_run(client, record).info.run_id for record in records} == {run.info.run_id for run in runs}
