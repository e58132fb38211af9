"""Real-world force models: behaviour, and a fast end-to-end stage run into a real SQLite MLflow store."""

import json
import time
from functools import partial

import numpy as np
import pytest
import torch
import yaml
from mlflow.tracking import MlflowClient

from elastic_context.cli import main as cli_main
from elastic_context.config import RealConfig
from elastic_context.data import real
from elastic_context.data.real_dataset import write_dataset
from elastic_context.errors import ConfigError
from elastic_context.models.mlp import Standardizer, mlp
from elastic_context.models.real_module import RealForceModule
from elastic_context.reports.real import write_report
from elastic_context.stages import train_real as stage
from elastic_context.errors import TrackingError
from elastic_context.training.real import build_module
from synthetic import write_textile

STITCHES = ("Garter", "Rib", "Seed", "Stockinette")


def test_standardizer_is_invertible():
    values = torch.tensor([[1.0, 10.0], [3.0, 10.0], [5.0, 10.0]])
    norm = Standardizer(2).fit(values)
    np.testing.assert_allclose(norm(values)[:, 0].numpy(), [-1.2247449, 0.0, 1.2247449], rtol=1e-6)
    assert torch.all(norm(values)[:, 1] == 0)  # a constant column passes through, no division by zero
    torch.testing.assert_close(norm.inverse(norm(values)), values)


def test_force_is_width_times_predicted_stress_and_one_step_lowers_the_loss():
    torch.manual_seed(0)
    module = RealForceModule(mlp(2, (8, 8), 1), n_features=2, optimizer=partial(torch.optim.Adam, lr=1e-2))
    features = torch.rand(64, 2)
    width = torch.full((64,), 0.1)
    force = 50.0 * features[:, 0] * (1 + features[:, 1]) * width
    base = torch.zeros(64)
    module.fit_normalisers(features, force, width)
    torch.testing.assert_close(module(features, 2 * width, base), 2 * module(features, width, base))
    torch.testing.assert_close(module(features, width, base + 7.0), module(features, width, base))  # the MLP has no base
    optimiser = module.configure_optimizers()
    before, _ = module.model_step((features, force, width, base))
    before.backward()
    assert all(torch.isfinite(p.grad).all() for p in module.parameters())
    optimiser.step()
    after, _ = module.model_step((features, force, width, base))
    assert after < before


def test_ec_curve_starts_at_its_reference_is_zero_at_zero_strain_and_learns_a_correction():
    torch.manual_seed(0)
    module = build_module("ec_curve", 3, (8, 8), 1e-2, sigma_max=180.0)
    u = torch.linspace(0.0, 1.5, 64).unsqueeze(-1)
    base = 180.0 * u.squeeze(-1) ** 2  # a stiffening reference curve [N/m]
    width = torch.full((64,), 0.1)
    force = 1.2 * base * width  # the truth: 20 % stiffer than the reference
    module.fit_normalisers(u, force, width)
    torch.testing.assert_close(module(u, width, base), base * width)  # untrained: exactly the reference
    optimiser = module.configure_optimizers()
    for _ in range(50):
        optimiser.zero_grad()
        loss, _ = module.model_step((u, force, width, base))
        loss.backward()
        optimiser.step()
    assert module.model_step((u, force, width, base))[0] < 0.2 * torch.mean(((base * width - force) / module.force_scale) ** 2)
    zero = module(torch.zeros(1, 1), torch.full((1,), 0.1), torch.zeros(1))
    assert zero.item() == 0.0  # the correction is scaled by u: no force without strain, whatever the weights


@pytest.fixture()
def tiny_project(tmp_path, monkeypatch):
    source = tmp_path / "recordings"
    source.mkdir()
    rng = np.random.default_rng(0)
    for stitch in STITCHES:
        for direction in ("X", "Y"):
            write_textile(source, f"Yarn {stitch} {direction}", modulus=float(rng.uniform(250, 600)),
                          n_trials=3, curvature=float(rng.uniform(0, 2)))
    params = {"real": {"source_dir": str(source)},
              "train_real": {"models": ["mlp", "ec_curve"], "n_ec": [0, 1], "seeds": [0, 1], "epochs": 3, "batch_size": 64}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    cfg = RealConfig(source_dir=str(source))
    result = real.load_directory(source, cfg)
    write_dataset(tmp_path / "dataset.h5", result.textiles, cfg.sigma_max, cfg.n_ec_max, cfg.n_steps)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    return tmp_path, uri


def run_stage(root, model, n_ec, seed):
    return stage.run(root / "params.yaml", model, n_ec, seed, root / "dataset.h5", root / "metrics", root / "models",
                     root / "results")


def test_stage_end_to_end_metrics_mlflow_report_and_evaluate(tiny_project, capsys):
    root, uri = tiny_project
    for model in ("mlp", "ec_curve"):
        for n_ec in (0, 1):
            for seed in (0, 1):
                payload = run_stage(root, model, n_ec, seed)
                assert np.isfinite(payload["force_mse"]) and payload["force_mse"] > 0
                assert len(payload["test_textiles"]) == 4 and payload["model"] == model
    saved = json.loads((root / "results" / "mlp" / "1" / "0.json").read_text())
    assert {"force_mse", "reference_mse", "pchip_reference_mse", "floor_mse", "per_textile"} <= set(saved)
    assert saved["reference_mse"] is not None and json.loads((root / "results/mlp/0/0.json").read_text())["reference_mse"] is None
    curve = json.loads((root / "results" / "ec_curve" / "1" / "0.json").read_text())
    assert curve["pchip_reference_mse"] == saved["pchip_reference_mse"] and curve["test_textiles"] == saved["test_textiles"]
    # the declared metrics: the scalars (no references without an EC), no per-textile keys
    declared = {n: json.loads((root / "metrics" / "mlp" / n / "0.json").read_text()) for n in ("0", "1")}
    assert declared["1"] == {"force_mse": saved["force_mse"], "reference_mse": saved["reference_mse"],
                             "pchip_reference_mse": saved["pchip_reference_mse"], "floor_mse": saved["floor_mse"]}
    assert set(declared["0"]) == {"force_mse", "floor_mse"}

    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(stage.EXPERIMENT)
    runs = client.search_runs([experiment.experiment_id])
    assert sorted(r.info.run_name for r in runs) == sorted(
        f"{m}-nec{n}-seed{s}" for m in ("mlp", "ec_curve") for n in (0, 1) for s in (0, 1))
    run = next(r for r in runs if r.info.run_name == "mlp-nec1-seed0")
    assert {"test/force_mse", "test/floor_mse", "test/reference_mse", "test/pchip_reference_mse", "train/loss"} <= set(run.data.metrics)
    assert len(client.get_metric_history(run.info.run_id, "train/loss")) == 3
    assert run.data.params["n_ec"] == "1" and run.data.params["model"] == "mlp" and run.data.tags["seed"] == "0"
    assert "git_commit" in run.data.tags
    from importlib import metadata
    assert run.data.tags["version.torch"] == metadata.version("torch")
    assert {f"version.{p}" for p in ("pytorch-lightning", "torch-geometric", "pybullet", "mlflow", "dvc")} <= set(run.data.tags)
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"per_textile.csv", "0_forecast.png"} <= artifacts

    run_stage(root, "mlp", 1, 0)  # a rerun: the older run is tagged, not duplicated silently
    again = client.search_runs([experiment.experiment_id], filter_string="tags.`mlflow.runName` = 'mlp-nec1-seed0'")
    assert sorted(r.data.tags["superseded"] for r in again) == ["false", "true"]

    summary = write_report(root / "results", root / "reports", models=("mlp", "ec_curve"), n_ecs=(0, 1), seeds=(0, 1))
    assert [row["n_ec"] for row in summary["rows"]] == [0, 1]
    comparisons = summary["comparisons"]
    assert comparisons["mlp/nec0_vs_nec1"]["per_seed"]["pairs"] == 2
    assert comparisons["ec_curve/nec0_vs_nec1"]["per_textile"]["pairs"] == 8  # 2 seeds × 4 test textiles
    assert comparisons["ec_curve/nec1_vs_pchip_reference"]["per_seed"]["pairs"] == 2
    declared = json.loads((root / "reports" / "real_nec.json").read_text())
    assert declared["mlp_mse"] == {"nec0": summary["rows"][0]["mlp_mse_mean"], "nec1": summary["rows"][1]["mlp_mse_mean"]}
    assert set(declared) == {"mlp_mse", "mlp_std", "ec_curve_mse", "ec_curve_std", "reference_mse",
                             "pchip_reference_mse", "floor_mse"}
    assert set(declared["reference_mse"]) == set(declared["pchip_reference_mse"]) == {"nec1"}
    markdown = (root / "reports" / "real_nec.md").read_text()
    assert markdown.startswith("# Real textiles") and "| EC curve vs monotone-cubic reference, n_EC = 1 | " in markdown
    assert (root / "reports" / "figures" / "real_mse_vs_nec.png").stat().st_size > 1000

    code = cli_main(["real", "evaluate", "--data-dir", str(root / "recordings"), "--models", str(root / "models")])
    output = json.loads(capsys.readouterr().out)
    assert code == 0 and set(output) == {"mlp", "ec_curve"} and set(output["ec_curve"]) == {"0", "1"}
    scored = output["mlp"]["1"]
    assert scored["models"] == 2 and len(scored["per_textile"]) == 8
    # each seed's model saw 4 of the 8 textiles: 2 × 4 unseen and 2 × 4 seen (model, textile) pairs
    assert scored["unseen"]["pairs"] == 8 and scored["seen"]["pairs"] == 8
    for seed in (0, 1):
        for textile in json.loads((root / "results" / "mlp" / "1" / f"{seed}.json").read_text())["test_textiles"]:
            assert scored["per_textile"][textile]["seen_in_training_by"] < 2
    unseen_by_seed = [json.loads((root / "results/mlp/1" / f"{s}.json").read_text())["per_textile"] for s in (0, 1)]
    expected = np.mean([value for per in unseen_by_seed for value in per.values()])
    assert scored["unseen"]["mse_mean"] == pytest.approx(expected, rel=1e-5)  # the stage's own test scores


def test_same_params_twice_give_identical_metrics(tiny_project):
    root, _ = tiny_project
    first = run_stage(root, "ec_curve", 1, 1)
    second = run_stage(root, "ec_curve", 1, 1)
    assert first["force_mse"] == second["force_mse"] and first["per_textile"] == second["per_textile"]


def test_unreachable_tracking_store_fails_before_training(tiny_project, monkeypatch):
    root, _ = tiny_project
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:9")  # discard port: nothing listens
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "2")
    with pytest.raises(TrackingError, match="unreachable"):
        run_stage(root, "mlp", 0, 0)
    assert not (root / "metrics").exists() and not (root / "models").exists()


def test_the_mlflow_run_spans_its_training_and_the_experiment_opens_as_model_training(tiny_project, monkeypatch):
    root, uri = tiny_project
    spans = []
    train = stage.train_and_evaluate

    def timed(*args, **kwargs):
        started = time.time() * 1000
        result = train(*args, **kwargs)
        spans.append((started, time.time() * 1000))
        return result

    monkeypatch.setattr(stage, "train_and_evaluate", timed)
    run_stage(root, "ec_curve", 1, 0)
    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(stage.EXPERIMENT)
    assert experiment.tags["mlflow.experimentKind"] == "custom_model_development"
    (run,) = client.search_runs([experiment.experiment_id])
    (started, ended), = spans
    assert run.info.start_time <= started and run.info.end_time >= ended  # its Duration covers the training
    assert run.info.end_time - run.info.start_time < (ended - started) + 10_000  # and is not inflated


def test_cuda_where_there_is_none_fails_before_training_naming_the_key(tiny_project, monkeypatch):
    root, _ = tiny_project
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"]["accelerator"] = "cuda"
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match=r"train_real\.accelerator: 'cuda' is not available on this machine"):
        run_stage(root, "mlp", 1, 0)
    assert not (root / "metrics").exists() and not (root / "results").exists()
