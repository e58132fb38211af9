"""A training stage's runs: their inputs key (what each reads, as dvc.yaml declares it), which runs
are stale, and training those here, in local processes, or with an in-process executor for the
cluster hand-over (tests/test_pipeline.py runs the real thing on 2 Dask workers)."""

from __future__ import annotations

import json
import shutil
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch

from elastic_context.cluster import compute
from elastic_context.tracking import mlflow_runs
from elastic_context.config import load_params
from elastic_context.stages import train_real as train_real_stage
from elastic_context.stages import train_sim as train_sim_stage
from elastic_context.training import stage_runs
from elastic_context.training.stage_runs import StageRuns

ROOT = Path(__file__).resolve().parents[1]
PARAMS = load_params(ROOT / "params.yaml")


def edited(section: str, **values):
    return PARAMS.model_copy(update={section: getattr(PARAMS, section).model_copy(update=values)})


@pytest.fixture()
def data(tmp_path):
    directory = tmp_path / "episodes"
    directory.mkdir()
    (directory / "k20.h5").write_bytes(b"one")
    return directory


def sim_runs(params, data, dvc_yaml=ROOT / "dvc.yaml"):
    return StageRuns.of("train_sim", params, train_sim_stage.AXES, data, dvc_yaml)


def real_runs(params, data):
    """train_real's runs as its stage selects them: the stretch split on its own seeds."""
    cfg = params.train_real
    selection = stage_runs.Selection(("train_real.stretch_seeds",), lambda item: item["seed"] in cfg.seeds_of(item["split"]))
    return StageRuns.of("train_real", params, train_real_stage.AXES, data, keep=selection)


def keys(runs: StageRuns) -> dict[tuple, str]:
    return {tuple(item.values()): runs.key(item) for item in runs.items}


def test_the_runs_are_the_product_of_the_params_lists_in_their_order(data):
    runs = sim_runs(PARAMS, data)
    assert [tuple(item.values()) for item in runs.items] == [(v, s) for v in PARAMS.train_sim.variants
                                                             for s in PARAMS.train_sim.seeds]
    # stitch: 4 fold seeds; stretch: 2 initialisations; 2 models × 6 n_EC each
    assert len(real_runs(PARAMS, data).items) == 2 * 6 * (4 + 2)


def test_a_new_seed_or_n_ec_value_adds_runs_and_leaves_every_other_key_as_it_was(data):
    before = keys(sim_runs(PARAMS, data))
    after = keys(sim_runs(edited("train_sim", seeds=(*PARAMS.train_sim.seeds, 9)), data))
    assert {item: key for item, key in after.items() if item in before} == before
    assert set(after) - set(before) == {(v, 9) for v in PARAMS.train_sim.variants}
    before = keys(real_runs(PARAMS, data))
    after = keys(real_runs(edited("train_real", n_ec=(*PARAMS.train_real.n_ec, 6)), data))
    assert {item: key for item, key in after.items() if item in before} == before
    assert {item[2] for item in set(after) - set(before)} == {6}


def test_the_stretch_splits_seeds_select_runs_and_change_no_other_runs_key(data):
    before = keys(real_runs(PARAMS, data))
    after = keys(real_runs(edited("train_real", stretch_seeds=(0,)), data))
    assert {item: key for item, key in before.items() if item in after} == after
    assert {(item[0], item[3]) for item in set(before) - set(after)} == {("stretch", 1)}
    assert {item[3] for item in before if item[0] == "stitch"} == {0, 1, 2, 3}


def test_a_declared_key_changes_every_run_and_an_undeclared_one_none(data):
    before = keys(sim_runs(PARAMS, data))
    changed = keys(sim_runs(edited("train_sim", lr=PARAMS.train_sim.lr * 2), data))
    assert all(changed[item] != key for item, key in before.items())
    assert keys(sim_runs(edited("simulate", a_max_m=0.1), data)) != before  # train_sim declares simulate.a_max_m
    for section, values in (("train_sim", {"workers": 2}), ("pull", {"alphas": (0.2,)}), ("train_real", {"lr": 1.0}),
                            ("simulate", {"friction": 0.9})):  # read by no train_sim run (the episodes' digest is)
        assert keys(sim_runs(edited(section, **values), data)) == before, section
    assert keys(real_runs(edited("train_real", workers=1), data)) == keys(real_runs(PARAMS, data))


def test_the_key_follows_the_data_and_the_stages_declared_modules(tmp_path, data):
    before = keys(sim_runs(PARAMS, data))
    (data / "k20.h5").write_bytes(b"two")
    assert keys(sim_runs(PARAMS, data)) != before
    (data / "k20.h5").write_bytes(b"one")
    assert keys(sim_runs(PARAMS, data)) == before
    # the project's dvc.yaml and sources, then one kernel line edited
    shutil.copy(ROOT / "dvc.yaml", tmp_path / "dvc.yaml")
    shutil.copytree(ROOT / "src", tmp_path / "src", ignore=shutil.ignore_patterns("__pycache__"))
    assert keys(sim_runs(PARAMS, data, tmp_path / "dvc.yaml")) == before
    kernel = tmp_path / "src/elastic_context/models/csrc/fused.cpp"
    kernel.write_text(kernel.read_text() + "\n// an edit\n")
    assert keys(sim_runs(PARAMS, data, tmp_path / "dvc.yaml")) != before


def test_a_run_is_stale_until_its_record_holds_its_key_and_all_its_files_exist(tmp_path, data):
    runs = StageRuns("stage", ({"seed": 0}, {"seed": 1}), "inputs")
    files = lambda item: [tmp_path / f"{item['seed']}.pt", record(item)]  # noqa: E731
    record = lambda item: tmp_path / f"{item['seed']}.json"  # noqa: E731
    assert runs.stale(files, record) == list(runs.items)
    for item in runs.items:
        files(item)[0].write_bytes(b"weights")
        record(item).write_text(json.dumps({mlflow_runs.INPUTS_KEY_TAG: runs.key(item)}))
    assert runs.stale(files, record) == []
    (tmp_path / "1.pt").unlink()
    assert runs.stale(files, record) == [{"seed": 1}]
    record({"seed": 0}).write_text(json.dumps({mlflow_runs.INPUTS_KEY_TAG: "an older key"}))
    assert runs.stale(files, record) == [{"seed": 0}, {"seed": 1}]
    record({"seed": 0}).write_text("{not json")
    assert runs.stale(files, record) == [{"seed": 0}, {"seed": 1}]


def test_files_of_runs_the_params_no_longer_list_are_removed_with_their_empty_folders(tmp_path):
    kept, dropped = tmp_path / "ec1/0.json", tmp_path / "ec5/0.json"
    for path in (kept, dropped, tmp_path / "ec1/.gitignore"):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")
    assert sorted(stage_runs.remove_unlisted(tmp_path, {kept})) == sorted([dropped, tmp_path / "ec1/.gitignore"])
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == ["ec1", "ec1/0.json"]
    assert stage_runs.remove_unlisted(tmp_path / "absent", set()) == []


def record_threads(data, seed):
    return {"data": data, "seed": seed, "threads": torch.get_num_threads()}


def seeded_training(data, seed):
    """A stand-in run with float arithmetic whose bits depend on the thread count and the seed."""
    torch.manual_seed(seed)
    weights = torch.randn(256, 256)
    for _ in range(20):
        weights = torch.tanh(weights @ weights.t() / 16.0)
    return {"data": data, "seed": seed, "weights": weights, "threads": torch.get_num_threads()}


def collect(stage, todo, task, data, threads=1, workers=2):
    finished = {}
    stage_runs.train(stage, todo, task, data, threads, workers, lambda item, outcome: finished.update({item["seed"]: outcome}))
    return finished


def test_one_stale_run_or_one_worker_trains_in_this_process_at_its_thread_count(monkeypatch, capsys):
    monkeypatch.delenv(compute.SCHEDULER_ENV, raising=False)
    threads = torch.get_num_threads()
    try:
        (outcome,) = collect("stage", [{"seed": 1}], record_threads, "the data").values()
        assert outcome.result == {"data": "the data", "seed": 1, "threads": 1}
        assert outcome.ran_on == "local process" and outcome.started_ms <= outcome.ended_ms
        trained = collect("stage", [{"seed": 0}, {"seed": 1}], record_threads, "d", workers=1)
        assert [o.result["seed"] for o in trained.values()] == [0, 1]
    finally:
        torch.set_num_threads(threads)
    assert "stage: 2 run(s) in this process" in capsys.readouterr().err


@pytest.mark.slow  # a pool of processes importing torch: CI runs it, the inner loop does not
def test_several_stale_runs_train_in_local_processes_bit_identically_to_one_here(monkeypatch):
    monkeypatch.delenv(compute.SCHEDULER_ENV, raising=False)
    finished = collect("stage", [{"seed": seed} for seed in range(3)], seeded_training, "d")
    threads = torch.get_num_threads()
    try:
        for seed, outcome in finished.items():
            here = stage_runs.run_pinned(1, seeded_training, "d", {"seed": seed}).result
            assert outcome.result["threads"] == 1 and outcome.result["seed"] == seed
            assert torch.equal(outcome.result["weights"], here["weights"])  # bit for bit
    finally:
        torch.set_num_threads(threads)
    assert sorted(finished) == [0, 1, 2]


@contextmanager
def in_process_executor(workers, imports=()):
    with ThreadPoolExecutor(max_workers=1) as pool:
        yield compute.Executor(pool.submit, as_completed, "an in-process pool")


def test_with_a_cluster_even_one_run_goes_to_the_workers(monkeypatch, capsys):
    monkeypatch.setenv(compute.SCHEDULER_ENV, "tcp://cluster:8786")
    monkeypatch.setattr(compute, "executor", in_process_executor)
    finished = collect("stage", [{"seed": 3}], lambda data, seed: {"seed": seed, "data": data}, "d",
                       threads=torch.get_num_threads())
    assert finished[3].result == {"seed": 3, "data": "d"}
    assert "stage: 1 run(s) on an in-process pool" in capsys.readouterr().err


def test_a_failed_run_lets_the_others_finish_then_fails_the_stage(monkeypatch, capsys):
    monkeypatch.setenv(compute.SCHEDULER_ENV, "tcp://cluster:8786")
    monkeypatch.setattr(compute, "executor", in_process_executor)

    def task(data, seed):
        if seed == 1:
            raise ValueError("diverged")
        return seed

    finished = {}
    with pytest.raises(ValueError, match="diverged"):
        stage_runs.train("stage", [{"seed": s} for s in range(3)], task, None, torch.get_num_threads(), 2,
                         lambda item, outcome: finished.update({item["seed"]: outcome.result}))
    assert finished == {0: 0, 2: 2}  # written before the stage failed: the next repro trains only seed 1
    assert "stage: run 1 failed: diverged" in capsys.readouterr().err
