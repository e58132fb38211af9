"""Runs of a DVC matrix stage: DVC's item names, run keys, the run cache, and training ahead (in
local processes here, and with an in-process executor for the cluster hand-over;
tests/test_pipeline.py runs the real thing on 2 Dask workers)."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch

from elastic_context import compute
from elastic_context.config import load_params
from elastic_context.stages import train_real as train_real_stage
from elastic_context.training import matrix_runs
from elastic_context.training.matrix_runs import Matrix, Outcome, RunCache, outcome_for

ROOT = Path(__file__).resolve().parents[1]
DVC = Path(sys.executable).parent / "dvc"


def matrices(params_path: Path = ROOT / "params.yaml", data: Path = ROOT / "params.yaml") -> list[Matrix]:
    params = load_params(params_path)
    return [Matrix.of("train_real", params.train_real, train_real_stage.MATRIX_AXES, data),
            Matrix.of("train_sim", params.train_sim, {"variant": "variants", "seed": "seeds"}, data)]


def test_items_are_named_and_ordered_as_dvc_expands_the_matrix():
    listed = subprocess.run([str(DVC), "stage", "list", "--name-only"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.split()
    for matrix in matrices():
        assert [matrix.dvc_name(item) for item in matrix.items] == [n for n in listed if n.startswith(matrix.stage + "@")]


def test_the_key_follows_what_the_run_reads_and_nothing_else(tmp_path, monkeypatch):
    data = tmp_path / "episodes"
    data.mkdir()
    (data / "k20.h5").write_bytes(b"one")
    cfg = load_params(ROOT / "params.yaml").train_sim
    axes = {"variant": "variants", "seed": "seeds"}
    matrix = Matrix.of("train_sim", cfg, axes, data)
    item = {"variant": "ec1", "seed": 0}
    key = matrix.key(item)
    assert matrix.key({"variant": "ec1", "seed": 1}) != key
    assert Matrix.of("train_real", cfg, axes, data).key(item) != key
    assert Matrix.of("train_sim", cfg.model_copy(update={'lr': cfg.lr * 2}), axes, data).key(item) != key
    # more seeds in the matrix: the runs already there read the same, so keep their keys
    assert Matrix.of("train_sim", cfg.model_copy(update={'seeds': (*cfg.seeds, 99)}), axes, data).key(item) == key
    (data / "k20.h5").write_bytes(b"two")
    assert Matrix.of("train_sim", cfg, axes, data).key(item) != key
    (data / "k20.h5").write_bytes(b"one")
    assert Matrix.of("train_sim", cfg, axes, data).key(item) == key
    monkeypatch.setattr(compute, "code_digest", lambda package_dir=None: "other code")
    assert matrix.key(item) != key


def test_an_edit_to_the_kernel_source_changes_the_code_digest_and_so_the_run_key(tmp_path, monkeypatch):
    import shutil

    copies = []
    for name in ("as_checked_out", "kernel_edited"):
        copies.append(tmp_path / name / "elastic_context")
        shutil.copytree(Path(compute.__file__).parent, copies[-1], ignore=shutil.ignore_patterns("__pycache__"))
    kernel = copies[1] / "models" / "csrc" / "fused.cpp"
    kernel.write_text(kernel.read_text() + "\n// an edit\n")
    before, after = compute.code_digest(copies[0]), compute.code_digest(copies[1])
    assert before == compute.code_digest(Path(compute.__file__).parent)  # the digest reads the sources, not the path
    assert after != before
    matrix, item = matrices()[1], {"variant": "ec1", "seed": 0}
    monkeypatch.setattr(compute, "code_digest", lambda package_dir=None: before)
    key = matrix.key(item)
    monkeypatch.setattr(compute, "code_digest", lambda package_dir=None: after)
    assert matrix.key(item) != key  # a cluster's cached result of the old kernel is not handed to the new


def record_threads(data, seed):
    return {"data": data, "seed": seed, "threads": torch.get_num_threads()}


def test_a_run_with_no_stale_sibling_trains_here_at_its_thread_count_and_caches_nothing(tmp_path, monkeypatch):
    monkeypatch.delenv(compute.SCHEDULER_ENV, raising=False)
    monkeypatch.setattr(matrix_runs, "stale_items", lambda m, current: [])
    matrix = Matrix("stage", ({"seed": 0}, {"seed": 1}), {})
    threads = torch.get_num_threads()
    try:
        outcome = outcome_for(matrix, {"seed": 1}, record_threads, "the data", threads=1, workers=2,
                              cache_root=tmp_path)
    finally:
        torch.set_num_threads(threads)
    assert outcome.result == {"data": "the data", "seed": 1, "threads": 1}
    assert outcome.ran_on == "local process" and outcome.started_ms <= outcome.ended_ms
    assert list(tmp_path.iterdir()) == []


def seeded_training(data, seed):
    """A stand-in run with float arithmetic whose bits depend on the thread count and the seed."""
    torch.manual_seed(seed)
    weights = torch.randn(256, 256)
    for _ in range(20):
        weights = torch.tanh(weights @ weights.t() / 16.0)
    return {"data": data, "seed": seed, "weights": weights, "threads": torch.get_num_threads()}


def test_without_a_cluster_the_first_item_trains_its_stale_siblings_in_local_processes_bit_identically(
        tmp_path, monkeypatch):
    monkeypatch.delenv(compute.SCHEDULER_ENV, raising=False)
    items = tuple({"seed": seed} for seed in range(3))
    matrix = Matrix("stage", items, {"config": {"lr": 0.01}})
    monkeypatch.setattr(matrix_runs, "stale_items", lambda m, current: [i for i in m.items if i != current])
    first = outcome_for(matrix, {"seed": 0}, seeded_training, "d", threads=1, workers=2, cache_root=tmp_path)
    assert first.ran_on == "local process" and len(list((tmp_path / "stage").glob("*.pt"))) == 2
    threads = torch.get_num_threads()
    try:
        for seed in (0, 1, 2):
            taken = first if seed == 0 else outcome_for(matrix, {"seed": seed}, seeded_training, "d", 1, 2, tmp_path)
            here = matrix_runs.run_pinned(1, seeded_training, "d", {"seed": seed}).result
            assert taken.result["threads"] == 1 and taken.result["seed"] == seed
            assert torch.equal(taken.result["weights"], here["weights"])  # bit for bit
    finally:
        torch.set_num_threads(threads)
    assert list((tmp_path / "stage").glob("*.pt")) == []


def test_how_many_processes_train_is_not_part_of_a_run_key():
    cfg = load_params(ROOT / "params.yaml").train_real
    one, two = (Matrix.of("train_real", cfg.model_copy(update={"workers": w}), train_real_stage.MATRIX_AXES, None)
                for w in (1, 2))
    item = one.items[0]
    assert one.key(item) == two.key(item)


def test_the_run_cache_hands_a_result_to_its_item_once_and_drops_what_no_item_can_take(tmp_path):
    cache = RunCache(tmp_path)
    cache.put("a", Outcome({"force_mse": 1.5}, 1, 2, "dask worker w0"))
    cache.put("b", Outcome({"force_mse": 2.5}, 1, 2, "dask worker w1"))
    assert cache.take("a").result == {"force_mse": 1.5}
    assert cache.take("a") is None
    cache.keep_only({"a"})
    assert cache.take("b") is None and list(tmp_path.iterdir()) == []


@contextmanager
def in_process_executor(workers):
    with ThreadPoolExecutor(max_workers=1) as pool:
        yield compute.Executor(pool.submit, as_completed, "an in-process pool")


def test_with_a_cluster_the_first_item_trains_every_stale_run_and_the_next_ones_take_theirs(tmp_path, monkeypatch):
    monkeypatch.setenv(compute.SCHEDULER_ENV, "tcp://cluster:8786")
    monkeypatch.setattr(compute, "executor", in_process_executor)
    items = tuple({"seed": seed} for seed in range(4))
    matrix = Matrix("stage", items, {"config": {"lr": 0.01}})
    asked = []

    def stale(m, current):  # as DVC would answer: seed 3 is up to date
        asked.append(current)
        return [item for item in m.items if item != current and item["seed"] != 3]

    monkeypatch.setattr(matrix_runs, "stale_items", stale)
    trained = []

    def task(data, seed):
        trained.append(seed)
        return {"seed": seed, "data": data}

    first = outcome_for(matrix, {"seed": 0}, task, "d", threads=torch.get_num_threads(), workers=2,
                        cache_root=tmp_path)
    assert first.result == {"seed": 0, "data": "d"} and sorted(trained) == [0, 1, 2]
    assert len(list((tmp_path / "stage").glob("*.pt"))) == 2
    for seed in (1, 2):  # DVC's next items: their results wait in the cache, nothing trains
        assert outcome_for(matrix, {"seed": seed}, task, "d", 1, 2, tmp_path).result == {"seed": seed, "data": "d"}
    assert sorted(trained) == [0, 1, 2] and asked == [{"seed": 0}]
    assert list((tmp_path / "stage").glob("*.pt")) == []


def test_with_a_cluster_another_runs_failure_is_left_to_its_own_stage(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(compute.SCHEDULER_ENV, "tcp://cluster:8786")
    monkeypatch.setattr(compute, "executor", in_process_executor)
    matrix = Matrix("stage", ({"seed": 0}, {"seed": 1}), {})
    monkeypatch.setattr(matrix_runs, "stale_items", lambda m, current: [{"seed": 1}])

    def task(data, seed):
        if seed == 1:
            raise ValueError("diverged")
        return seed

    assert outcome_for(matrix, {"seed": 0}, task, None, torch.get_num_threads(), 2, tmp_path).result == 0
    assert "stage@1 failed while trained ahead (diverged); DVC reruns it as its own stage" in capsys.readouterr().out
    with pytest.raises(ValueError, match="diverged"):  # its own stage trains it again and fails loudly
        outcome_for(matrix, {"seed": 1}, task, None, torch.get_num_threads(), 2, tmp_path)


def test_dvc_says_which_other_items_are_stale(tmp_path, monkeypatch):
    env = {**os.environ, "PATH": f"{DVC.parent}{os.pathsep}{os.environ['PATH']}"}
    run = lambda *command: subprocess.run(command, cwd=tmp_path, env=env, check=True, capture_output=True)  # noqa: E731
    run("git", "init", "-q")
    run(str(DVC), "init", "-q")
    (tmp_path / "dvc.yaml").write_text("stages:\n  s:\n    matrix:\n      i: [1, 2, 3]\n"
                                       "    cmd: echo ${item.i} > o${item.i}\n    outs:\n      - o${item.i}\n")
    matrix = Matrix("s", ({"i": 1}, {"i": 2}, {"i": 3}), {})
    monkeypatch.chdir(tmp_path)
    assert matrix_runs.stale_items(matrix, {"i": 1}) == [{"i": 2}, {"i": 3}]
    run(str(DVC), "repro", "s@2")
    assert matrix_runs.stale_items(matrix, {"i": 1}) == [{"i": 3}]
    monkeypatch.chdir(tmp_path.parent)  # not a DVC repo: DVC cannot tell, so only the run itself
    assert matrix_runs.stale_items(matrix, {"i": 1}) == []
