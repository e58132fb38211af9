"""EC-GNN training on simulated textiles: splits, rollout feedback, a fast stage run into SQLite MLflow."""

import dataclasses
import json
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from mlflow.tracking import MlflowClient

from elastic_context.cli import main as cli_main
from elastic_context.config import SimulateConfig, variant_n_ec
from elastic_context.errors import ConfigError, DataError
from elastic_context.data import sim_graphs as sg
from elastic_context.sim import mesh, storage
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.records import Episode
from elastic_context.stages import train_sim as stage
from elastic_context.training.sim import rollout

GRID = 12
ADAM = partial(torch.optim.Adam, lr=1e-3)


def fake_episode(k: float, steps: int = 33) -> Episode:
    """A cloth whose grasped edges move down and whose force grows ∝ k (no simulator needed)."""
    rest = mesh.grid_vertices(GRID, 0.18)
    drop = np.linspace(0, 0.12, steps + 1)
    positions = np.stack([rest - np.array([0, 0, d]) * (np.abs(rest[:, 1:2]) / 0.09) for d in drop])
    force = 0.01 * k * drop / 0.12 + 0.1
    strain = np.linspace(0, 1, 50)
    stress = 300 * k * strain
    return Episode(k=k, stretch_strain=strain, stretch_stress=stress, stretch_force_raw=stress * 0.18e-3,
                   ec={1: np.array([300 * k]), 2: np.array([300 * k] * 2), 5: np.array([300 * k] * 5)},
                   positions=positions, actions=np.diff(positions[:, mesh.coarse_grasped_nodes(25, GRID)[0]].mean(1), axis=0),
                   force_vectors=np.zeros((steps + 1, 2, 3)), force=force, steps=100)


def train(tmp_path, episodes, variants=("ec1",), root=None, **settings) -> dict:
    """The stage on `episodes` with a fast params set (seed 0 of each variant): each run's detail."""
    root = root or tmp_path
    params = {"train_sim": {"epochs": 2, "batch_size": 16, "folds": 3, "val_textiles": 1, "variants": list(variants),
                            "seeds": [0], **settings}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    stage.run(tmp_path / "params.yaml", episodes, layout(root))
    return {v: json.loads((root / "results" / v / "0.json").read_text()) for v in variants}


def layout(root):
    return stage.Layout(root / "metrics", root / "models", root / "results", root / "forecasts", root / "runs")


def write_fake_episodes(directory: Path) -> Path:
    for k in (20.0, 40.0, 60.0, 80.0, 100.0, 119.0):
        storage.write_episode(storage.episode_path(directory, k), fake_episode(k), episode_config(SimulateConfig()), "test")
    return directory


@pytest.fixture()
def episodes(tmp_path):
    return write_fake_episodes(tmp_path / "episodes")


@pytest.fixture()
def store(mlflow_store, tmp_path, monkeypatch) -> str:
    """The stage's runs go to a new store in `tmp_path`, the working directory: its URI."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_store)
    monkeypatch.chdir(tmp_path)
    return mlflow_store


def test_split_never_puts_a_test_textile_in_training():
    train, val, test = sg.split_textiles([float(k) for k in range(20, 120)], seed=0, folds=5, val_textiles=8)
    assert len(test) == 20 and len(val) == 8 and len(train) == 72
    assert not (set(train) & set(test)) and not (set(val) & set(test)) and not (set(train) & set(val))


def test_folds_of_one_repetition_test_every_textile_once_and_span_k():
    ks = [float(k) for k in range(20, 40)]  # 20 textiles, 5 folds of 4
    tested = [sg.split_textiles(ks, seed, folds=5, val_textiles=3)[2] for seed in range(5)]
    assert sorted(k for fold in tested for k in fold) == ks
    for fold in tested:  # stratified: one textile from each block of 5 consecutive k
        assert [int((k - 20) // 5) for k in fold] == [0, 1, 2, 3]
    # the next repetition (seeds 5..9) draws another partition of the same kind
    assert [sg.split_textiles(ks, seed, 5, 3)[2] for seed in range(5, 10)] != tested


def test_validation_is_stratified_and_inside_the_training_range():
    ks = [float(k) for k in range(20, 40)]
    for seed in range(10):
        train, val, test = sg.split_textiles(ks, seed, folds=5, val_textiles=3)
        assert len(val) == 3 and min(train) < min(val) and max(val) < max(train)
        assert len({int((k - min(train)) // 6) for k in val}) >= 2  # not bunched in one part of the range


def test_too_few_textiles_for_the_folds_is_a_data_error():
    from elastic_context.errors import DataError

    with pytest.raises(DataError, match="train_sim.folds"):
        sg.split_textiles([20.0, 30.0], seed=0, folds=5, val_textiles=1)
    with pytest.raises(DataError, match="train_sim.val_textiles"):
        sg.split_textiles([20.0, 30.0, 40.0, 50.0, 60.0], seed=0, folds=5, val_textiles=3)
    train, val, test = sg.split_textiles([20.0, 30.0, 40.0, 50.0], seed=0, folds=4, val_textiles=1)
    assert len(test) == 1 and len(val) == 1 and len(train) == 2 and min(train) < val[0] < max(train)


def test_variant_contexts(episodes):
    textile = sg.load_textiles(episodes)[0]
    assert sg.context(textile, "baseline").tolist() == [1.0]
    assert sg.context(textile, "oracle").tolist() == [20.0]
    np.testing.assert_allclose(sg.context(textile, "ec2"), np.log([6000.0, 6000.0]))
    with pytest.raises(ConfigError, match="variant 'ec0' is not allowed"):
        variant_n_ec("ec0")


def test_the_oracle_of_a_textile_that_stiffens_is_given_k_crimp_and_damping(tmp_path):
    stiff = dataclasses.replace(fake_episode(40.0), crimp=0.5, damping=0.3, task_strain=0.8, approach_m=0.1)
    storage.write_episode(tmp_path / "k40.h5", stiff, episode_config(SimulateConfig()), "test")
    textile = sg.load_textile(tmp_path / "k40.h5")
    assert sg.context(textile, "oracle").tolist() == [40.0, 0.5, 0.3]
    assert sg.context_width("oracle", len(textile.oracle_values())) == 3 and sg.context_width("oracle") == 1
    assert sg.context_width("ec5", 3) == 5 and sg.context_width("baseline", 3) == 1  # only the oracle widens


def test_an_oracle_trained_on_textiles_that_stiffen_saves_loads_and_answers_with_three_values(tmp_path, store):
    from elastic_context.registry.forecasts import sim_example, sim_forces
    from elastic_context.training.sim import load_model

    episodes = tmp_path / "episodes"
    for index, k in enumerate((20.0, 40.0, 60.0, 80.0, 100.0, 119.0)):
        stiff = dataclasses.replace(fake_episode(k), crimp=0.1 * (index + 1), damping=1.5 / (index + 1),
                                    task_strain=0.9, approach_m=0.1)
        storage.write_episode(storage.episode_path(episodes, k), stiff, episode_config(SimulateConfig()), "test")
    train(tmp_path, episodes, variants=("oracle",))
    module, _ = load_model(tmp_path / "models" / "oracle" / "0.pt")
    assert module.network.context_width == 3
    textile = sg.load_textile(episodes / "k60.h5")
    request = sim_example(textile, "oracle")
    assert request["context"].tolist() == [60.0, pytest.approx(0.3), pytest.approx(0.5)]
    assert np.array_equal(sim_forces(module, "oracle", request), rollout(module, textile, "oracle")[1])
    with pytest.raises(DataError, match="context must hold 3 value"):
        sim_forces(module, "oracle", {**request, "context": np.array([60.0])})


def test_rollout_feeds_back_its_own_predictions(episodes):
    textile = sg.load_textiles(episodes)[0]

    class StandStill:
        device = torch.device("cpu")

        def predict(self, inputs, context):
            return torch.zeros(1, inputs.shape[1], 3), torch.zeros(1)

    positions, forces = rollout(StandStill(), textile, "ec1")
    # zero predicted displacement keeps the rollout at G^0, whatever the ground truth does
    np.testing.assert_array_equal(positions[-1], textile.positions[0])
    assert not np.allclose(positions[-1], textile.positions[-1])


def test_stage_end_to_end_into_sqlite_mlflow(tmp_path, episodes, store):
    uri = store
    payloads = train(tmp_path, episodes, ("baseline", "ec1"))
    for payload in payloads.values():
        assert {"force_mse_mean", "force_mse_std", "graph_mse_mean", "graph_mse_std"} <= set(payload)
        assert np.isfinite(payload["force_mse_mean"]) and len(payload["test_ks"]) == 2
    assert json.loads((tmp_path / "results" / "ec1" / "0.json").read_text())["variant"] == "ec1"
    declared = json.loads((tmp_path / "metrics" / "ec1" / "0.json").read_text())
    assert set(declared) == {"force_mse", "force_std", "graph_mse", "graph_std", "one_step_mse", "best_epoch"}
    assert declared["force_mse"] == payloads["ec1"]["force_mse_mean"]
    assert math.isclose(declared["graph_mse"], payloads["ec1"]["graph_mse_mean"] * 1e6)  # mm²
    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(stage.EXPERIMENT)
    runs = {r.info.run_name: r for r in client.search_runs([experiment.experiment_id])}
    assert set(runs) == {"baseline-seed0", "ec1-seed0"}
    metrics = set(runs["ec1-seed0"].data.metrics)
    assert {"train/loss", "val/loss", "val/force_mse", "test/force_mse_mean", "test/force_mse_std",
            "test/graph_mse_mean", "test/graph_mse_std"} <= metrics
    history = client.get_metric_history(runs["ec1-seed0"].info.run_id, "val/loss")
    assert len(history) == 2
    # stamped when each epoch ended, within the run's span (not 1970)
    info = runs["ec1-seed0"].info
    assert info.start_time <= history[0].timestamp <= history[1].timestamp <= info.end_time
    assert {"per_textile.csv", "0_forecast.png", "0.pt"} <= {a.path for a in client.list_artifacts(runs["ec1-seed0"].info.run_id)}
    assert runs["ec1-seed0"].data.params["variant"] == "ec1" and "dataset_dvc_md5" in runs["ec1-seed0"].data.params
    # the episodes as an MLflow dataset input, its digest the version dvc.lock records (the UI's Datasets column)
    from elastic_context.tracking import mlflow_runs
    (dataset,) = [d.dataset for d in runs["ec1-seed0"].inputs.dataset_inputs]
    assert dataset.name == "data/sim/episodes" and dataset.source_type == "dvc"
    assert dataset.digest == mlflow_runs.dvc_out_hash("data/sim/episodes") == runs["ec1-seed0"].data.params["dataset_dvc_md5"]
    assert runs["ec1-seed0"].data.tags["version.pybullet"] and runs["ec1-seed0"].data.tags["version.torch-geometric"]
    # the numerics path the run took: fused kernels (with their build flags) or eager, and its threads
    from elastic_context.models import fused
    tags = runs["ec1-seed0"].data.tags
    expected_path = "fused" if fused.fused_available() else "eager"
    assert tags["numerics.path"] == expected_path and tags["numerics.threads"] == "2"
    assert tags["numerics.cflags"] == (" ".join(fused.CFLAGS) if expected_path == "fused" else "none")


def test_a_saved_model_rolls_out_again_through_sim_evaluate(tmp_path, episodes, store, capsys):
    payload = train(tmp_path, episodes)["ec1"]
    assert cli_main(["sim", "evaluate", "--episodes", str(episodes), "--models", str(tmp_path / "models")]) == 0
    scored = json.loads(capsys.readouterr().out)["ec1"]
    train_ks = set(payload["test_ks"] + payload["val_ks"]) ^ {20.0, 40.0, 60.0, 80.0, 100.0, 119.0}
    assert scored["models"] == 1 and len(scored["per_textile"]) == 6
    assert {float(k) for k, row in scored["per_textile"].items() if row["seen_in_training_by"]} == train_ks
    assert scored["unseen"]["pairs"] == 3 and scored["seen"]["pairs"] == 3  # 3 folds: 2 test + 1 validation, 3 train
    for k in payload["test_ks"]:  # the stage's own rollout scores, from the saved weights
        expected = payload["per_textile"][f"{k:g}"]
        row = scored["per_textile"][f"{k:g}"]
        assert row["force_mse_mean"] == pytest.approx(expected["force_mse"], rel=1e-5)
        assert row["graph_mse_mean"] == pytest.approx(expected["graph_mse"], rel=1e-5)
    assert cli_main(["sim", "evaluate", "--episodes", str(episodes), "--models", str(tmp_path / "none")]) == 2
    assert "no trained models" in capsys.readouterr().err


def test_same_params_twice_give_identical_metrics(tmp_path, episodes, store):
    first, second = (train(tmp_path, episodes, root=tmp_path / f"run{i}")["ec1"] for i in (1, 2))
    assert first["per_textile"] == second["per_textile"] and first["force_mse_mean"] == second["force_mse_mean"]
    for name in ("forecasts/ec1/0.csv", "metrics/ec1/0.json", "models/ec1/0.pt"):
        assert (tmp_path / "run1" / name).read_bytes() == (tmp_path / "run2" / name).read_bytes(), name


def test_unreachable_tracking_store_fails_before_training(tmp_path, episodes, monkeypatch):
    from elastic_context.errors import TrackingError

    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:9")  # discard port: nothing listens
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "2")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(TrackingError, match="unreachable"):
        train(tmp_path, episodes)
    assert not (tmp_path / "metrics").exists() and not (tmp_path / "models").exists()


def test_training_noise_perturbs_positions_and_its_target_undoes_it():
    from elastic_context.models.gnn import ECGraphNet
    from elastic_context.models.sim_module import SimForceModule

    edges = torch.as_tensor(mesh.grid_edges(GRID))
    inputs = torch.rand(4, GRID * GRID, 7)
    displacement, force, context = torch.rand(4, GRID * GRID, 3), torch.rand(4), torch.ones(4, 1)

    def noisy(seed):
        module = SimForceModule(ECGraphNet(1, hidden=4, steps=1), edges, 1, ADAM, position_noise_m=0.01, noise_seed=seed)
        return module.with_position_noise((inputs, context, displacement, force))

    moved, same_context, target, same_force = noisy(3)
    assert same_context is context and same_force is force
    torch.testing.assert_close(moved[..., :3] + target, inputs[..., :3] + displacement)  # x̃ + target = x^{t+1}
    assert torch.equal(moved[..., 3:], inputs[..., 3:])  # actions and flags are not perturbed
    assert abs(float((moved[..., :3] - inputs[..., :3]).std()) - 0.01) < 0.001
    assert torch.equal(noisy(3)[0], moved) and not torch.equal(noisy(4)[0], moved)  # seeded, not global state
    clean = SimForceModule(ECGraphNet(1, hidden=4, steps=1), edges, 1, ADAM)
    assert clean.with_position_noise((inputs, context, displacement, force))[0] is inputs


@pytest.mark.parametrize("selection, key", [("rollout", "val/rollout_force_mse"), ("one_step", "val/loss")])
def test_the_kept_weights_are_those_of_the_best_epoch_by_the_selection_criterion(episodes, selection, key):
    from elastic_context.config import TrainSimConfig
    from elastic_context.training.sim import fit

    cfg = TrainSimConfig(epochs=5, batch_size=16, folds=3, val_textiles=1, selection=selection,
                         position_noise_m=0.001, val_rollout_every=2, threads=1)
    fitted = fit(sg.load_textiles(episodes), cfg, "ec1", seed=0)
    history = fitted.best.history
    rolled_out = [epoch for epoch, row in enumerate(history) if "val/rollout_force_mse" in row]
    assert len(history) == 5 and rolled_out == [1, 3, 4]  # every 2nd epoch and the last
    assert {"val/loss", "val/rollout_graph_mse"} <= set(history[1]) and "val/loss" in history[0]
    candidates = rolled_out if selection == "rollout" else range(5)
    assert fitted.best.best_epoch == min(candidates, key=lambda epoch: history[epoch][key])


def test_training_and_rollouts_run_through_the_network_forward_which_equals_the_reference(episodes, monkeypatch):
    """`ECGraphNet.forward` is the path training and rollouts take (the reader's first stop), and
    in float64 it is the PyG reference to 1e-12."""
    from torch_geometric.data import Batch, Data

    from elastic_context.config import TrainSimConfig
    from elastic_context.models.gnn import ECGraphNet
    from elastic_context.training.sim import fit

    calls = {"forward": 0, "reference": 0}
    forward, reference = ECGraphNet.forward, ECGraphNet.reference

    def counted(name, method):
        def wrapper(self, *args):
            calls[name] += 1
            return method(self, *args)
        return wrapper

    monkeypatch.setattr(ECGraphNet, "forward", counted("forward", forward))
    monkeypatch.setattr(ECGraphNet, "reference", counted("reference", reference))
    cfg = TrainSimConfig(epochs=1, batch_size=16, folds=3, val_textiles=1, threads=1)
    fitted = fit(sg.load_textiles(episodes), cfg, "ec1", seed=0)
    assert calls["forward"] > 0 and calls["reference"] == 0

    network = fitted.module.network.double()
    textile = fitted.by_k[fitted.test_ks[0]]
    x = torch.as_tensor(np.stack([sg.node_inputs(textile.positions[s], textile.actions[s], textile.grasped)
                                  for s in range(3)]))  # (3, V, 7)
    context = torch.as_tensor(np.stack([sg.context(textile, "ec1")] * 3))  # (3, 1)
    edges = torch.as_tensor(textile.edges)
    displacement, force = network(x, edges, context)
    batch = Batch.from_data_list([Data(x=x[g], edge_index=edges, edge_attr=context[g].expand(edges.shape[1], -1))
                                  for g in range(3)])
    ref_displacement, ref_force = network.reference(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
    torch.testing.assert_close(displacement.reshape(-1, 3), ref_displacement, atol=1e-12, rtol=1e-12)
    torch.testing.assert_close(force, ref_force, atol=1e-12, rtol=1e-12)


def test_sim_plan_prints_the_stop_its_margin_and_the_forecast_for_one_episode(tmp_path, episodes, store, capsys):
    from elastic_context import planning
    from elastic_context.training.sim import load_model

    train(tmp_path, episodes)
    episode = storage.episode_path(episodes, 60.0)
    textile = sg.load_textile(episode)
    limit = float(np.median(textile.force))
    command = ["sim", "plan", "--models", str(tmp_path / "models"), "--episode", str(episode), "--force-limit", str(limit)]
    assert cli_main([*command, "--margin", "0.05"]) == 0
    plan = json.loads(capsys.readouterr().out)
    forecast = rollout(load_model(tmp_path / "models/ec1/0.pt")[0], textile, "ec1")[1]
    assert plan["forecast_n"] == pytest.approx(forecast.tolist(), abs=1e-4) and plan["margin_n"] == 0.05
    assert plan["stop_actions"] == planning.planned_stop(forecast, limit, 0.05)
    assert plan["judged_by_the_recorded_force"]["violation"] == (plan["stop_actions"] > planning.best_stop(textile.force[1:], limit))
    step = np.linalg.norm(textile.actions[0])
    assert plan["stop_displacement_m"] == pytest.approx(plan["stop_actions"] * step)

    # the calibrated margin comes from the pull stage's calibration pulls
    calibration = {"calibration": {"ec1": {"0": [{"forecast_n": [0.0, 1.0], "true_n": [0.5, 3.0]}] * 19}}}
    (tmp_path / "pull_detail.json").write_text(json.dumps(calibration))  # each needs 2.0 − max(0, 1) = 1.0 at 2 N
    command = [*command[:-1], "2.0", "--calibration", str(tmp_path / "pull_detail.json"), "--alpha", "0.05"]
    assert cli_main(command) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["margin_n"] == pytest.approx(1.0) and plan["calibration_pulls"] == 19 and plan["alpha"] == 0.05
    assert cli_main([*command[:-4], "--calibration", str(tmp_path / "none.json")]) == 2
    assert "none.json: missing (the pull stage writes it" in capsys.readouterr().err
