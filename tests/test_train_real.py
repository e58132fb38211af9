"""Real-world force models: behaviour, and a fast end-to-end stage run into a real SQLite MLflow store."""

import json
import math
import re
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from mlflow.tracking import MlflowClient

from elastic_context.tracking import mlflow_runs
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
    module.fit_normalisers(features, force, width, features[:, 0].double())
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
    module.fit_normalisers(u, force, width, u[:, 0].double())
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


def write_tiny_project(tmp_path: Path) -> Path:
    """Synthetic recordings of 8 textiles (4 stitches × 2 directions), their dataset.h5 and params.yaml
    for a few-epoch stage, in `tmp_path`."""
    source = tmp_path / "recordings"
    source.mkdir()
    rng = np.random.default_rng(0)
    for stitch in STITCHES:
        for direction in ("X", "Y"):
            write_textile(source, f"Yarn {stitch} {direction}", modulus=float(rng.uniform(250, 600)),
                          n_trials=3, curvature=float(rng.uniform(0, 2)))
    params = {"real": {"source_dir": str(source)},
              "train_real": {"models": ["mlp", "ec_curve"], "n_ec": [0, 1], "seeds": [0, 1], "epochs": 3, "batch_size": 64,
                             "stitch_folds": 2}}  # 2 textiles a stitch: seeds 0 and 1 test each textile once
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    cfg = RealConfig(source_dir=str(source))
    result = real.load_directory(source, cfg)
    write_dataset(tmp_path / "dataset.h5", result.textiles, cfg.sigma_max, cfg.n_ec_max, cfg.n_steps)
    return tmp_path


@pytest.fixture()
def tiny_project(tmp_path, monkeypatch, mlflow_store):
    write_tiny_project(tmp_path)
    uri = mlflow_store
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    return tmp_path, uri


def run_all(root, splits=("stitch", "stretch")) -> dict:
    """The stage with the tiny project's runs on `splits`: each run's detail, by (split, model, n_ec, seed)."""
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"]["splits"] = list(splits)
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    stage.run(root / "params.yaml", root / "dataset.h5", LAYOUT(root))
    cfg = params["train_real"]
    return {(sp, m, n, s): json.loads((root / "results" / sp / m / str(n) / f"{s}.json").read_text())
            for sp in splits for m in cfg["models"] for n in cfg["n_ec"] for s in cfg["seeds"]}


def LAYOUT(root):  # noqa: N802 — reads as the constant it is per project
    return stage.Layout(root / "metrics", root / "models", root / "results", root / "runs")


def run_stage(root, model, n_ec, seed, split="stitch"):
    """The stage with the params listing this one run, trained afresh (its record removed first)."""
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"].update(splits=[split], models=[model], n_ec=[n_ec], seeds=[seed], stretch_seeds=[seed])
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    item = {"split": split, "model": model, "n_ec": n_ec, "seed": seed}
    LAYOUT(root).record(item).unlink(missing_ok=True)
    stage.run(root / "params.yaml", root / "dataset.h5", LAYOUT(root))
    return json.loads((root / "results" / split / model / str(n_ec) / f"{seed}.json").read_text())


@pytest.mark.slow  # the whole stage, 16 runs: CI runs it, the inner loop does not
def test_stage_end_to_end_metrics_mlflow_report_and_evaluate(tiny_project, capsys):
    root, uri = tiny_project
    payloads = run_all(root)
    assert len(payloads) == 16
    for (split, model, n_ec, seed), payload in payloads.items():
        assert np.isfinite(payload["force_mse"]) and payload["force_mse"] > 0
        assert len(payload["test_textiles"]) == 4 and payload["model"] == model
    results = root / "results" / "stitch"
    saved = json.loads((results / "mlp" / "1" / "0.json").read_text())
    assert {"force_mse", "reference_mse", "pchip_reference_mse", "floor_mse", "per_textile", "range_scores"} <= set(saved)
    assert saved["reference_mse"] is not None and json.loads((results / "mlp/0/0.json").read_text())["reference_mse"] is None
    curve = json.loads((results / "ec_curve" / "1" / "0.json").read_text())
    assert curve["pchip_reference_mse"] == saved["pchip_reference_mse"] and curve["test_textiles"] == saved["test_textiles"]
    # the stretch split holds out the same stretchiest textiles whatever the seed, and they reach past every training u
    stretch = [json.loads((root / "results/stretch/ec_curve/1" / f"{s}.json").read_text()) for s in (0, 1)]
    assert stretch[0]["test_textiles"] == stretch[1]["test_textiles"]
    assert stretch[0]["range_scores"]["model"]["beyond_frames"] > 0
    # the declared metrics: the scalars (no references without an EC), no per-textile keys
    declared = {n: json.loads((root / "metrics" / "stitch" / "mlp" / n / "0.json").read_text()) for n in ("0", "1")}
    assert declared["1"] == {"force_mse": saved["force_mse"], "reference_mse": saved["reference_mse"],
                             "pchip_reference_mse": saved["pchip_reference_mse"], "floor_mse": saved["floor_mse"]}
    assert set(declared["0"]) == {"force_mse", "floor_mse"}  # no references without an EC

    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(stage.EXPERIMENT)
    runs = client.search_runs([experiment.experiment_id])
    assert sorted(r.info.run_name for r in runs) == sorted(
        f"{split}-{m}-nec{n}-seed{s}" for split in ("stitch", "stretch") for m in ("mlp", "ec_curve") for n in (0, 1)
        for s in (0, 1))
    run = next(r for r in runs if r.info.run_name == "stitch-mlp-nec1-seed0")
    assert {"test/force_mse", "test/floor_mse", "test/reference_mse", "test/pchip_reference_mse", "train/loss",
            "test/force_mse_within", "test/beyond_frames", "train/u_max"} <= set(run.data.metrics)
    assert {k: run.data.tags[k] for k in ("numerics.path", "numerics.cflags", "numerics.threads")} == {
        "numerics.path": "eager", "numerics.cflags": "none", "numerics.threads": "1"}  # train_real.threads
    stretched = next(r for r in runs if r.info.run_name == "stretch-ec_curve-nec1-seed0")
    assert {"test/force_mse_beyond", "test/pchip_reference_mse_beyond"} <= set(stretched.data.metrics)
    assert len(client.get_metric_history(run.info.run_id, "train/loss")) == 3
    assert run.data.params["n_ec"] == "1" and run.data.params["model"] == "mlp" and run.data.tags["seed"] == "0"
    assert "git_commit" in run.data.tags
    from importlib import metadata
    assert run.data.tags["version.torch"] == metadata.version("torch")
    assert {f"version.{p}" for p in ("pytorch-lightning", "torch-geometric", "pybullet", "mlflow", "dvc")} <= set(run.data.tags)
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"per_textile.csv", "0_forecast.png"} <= artifacts

    # lineage from DVC to MLflow: the run's record beside the results (results/mlflow_runs/ in the pipeline)
    record = root / "runs" / "stitch" / "mlp" / "1" / "0.json"
    written = json.loads(record.read_text())
    assert written == {"experiment": stage.EXPERIMENT, "run_name": "stitch-mlp-nec1-seed0",
                       "inputs_key": written["inputs_key"]} and len(written["inputs_key"]) == 24
    assert mlflow_runs.find_run(client, written).info.run_id == run.info.run_id  # the run carries its key as a tag

    others = {p: p.read_text() for p in (root / "runs").rglob("*.json") if p != record}
    record.unlink()  # a run whose record is gone retrains, alone; the older MLflow run is tagged, not duplicated silently
    run_all(root)
    assert {p: p.read_text() for p in (root / "runs").rglob("*.json") if p != record} == others
    assert json.loads(record.read_text())["inputs_key"] == written["inputs_key"]
    again = client.search_runs([experiment.experiment_id], filter_string="tags.`mlflow.runName` = 'stitch-mlp-nec1-seed0'")
    assert sorted(r.data.tags["superseded"] for r in again) == ["false", "true"]
    current = next(r for r in again if r.data.tags["superseded"] == "false")
    assert json.loads(record.read_text()) == written  # the same inputs: the same record
    assert mlflow_runs.find_run(client, written).info.run_id == current.info.run_id != run.info.run_id

    summaries = write_report(root / "results", root / "reports", splits=("stitch", "stretch"), models=("mlp", "ec_curve"),
                             n_ecs=(0, 1), seeds=(0, 1))
    summary = summaries["stitch"]
    assert [row["n_ec"] for row in summary["rows"]] == [0, 1]
    families = summary["families"]  # every verdict on the distinct test textiles: 2 folds × 4 textiles
    assert families["mlp/vs_nec1"]["verdicts"][0].n == 8 and families["ec_curve/vs_nec1"]["verdicts"][0].n == 8
    assert families["ec_curve/within_vs_pchip_reference"]["verdicts"][1].n == 8
    assert summaries["stretch"]["families"]["ec_curve/vs_nec1"]["verdicts"][0].n == 4  # its 4 textiles, twice
    reports = json.loads((root / "reports" / "real_nec.json").read_text())
    declared = reports  # the first split family at the top, the others under their name
    assert "stitch" not in reports and set(reports["stretch"]) >= {"mlp_mse", "ec_curve_beyond_mse"}
    assert declared["mlp_mse"] == {"nec0": summary["rows"][0]["mlp_mse_mean"], "nec1": summary["rows"][1]["mlp_mse_mean"]}
    assert {"mlp_mse", "mlp_std", "ec_curve_mse", "ec_curve_std", "reference_mse", "pchip_reference_mse",
            "floor_mse"} <= set(declared)
    assert set(declared["reference_mse"]) == set(declared["pchip_reference_mse"]) == {"nec1"}
    stretch_row = summaries["stretch"]["range_rows"][1]
    assert reports["stretch"]["ec_curve_beyond_mse"]["nec1"] == stretch_row["ec_curve_beyond_mse"]
    assert stretch_row["beyond_frames"] > 0 and stretch_row["ec_curve_beyond_wins"][1] == 2
    markdown = (root / "reports" / "real_nec.md").read_text()
    assert markdown.startswith("# Real textiles") and "| EC curve vs monotone cubic, within the training range | 1 | " in markdown
    assert "## The stretch split (the 4 stretchiest textiles unseen; its seeds change only the initial weights" in markdown
    assert "## Stitch-stratified cross-validation (4 unseen textiles per seed, stratified by stitch pattern; " in markdown
    assert "/cubic beyond (wins)" in markdown
    for name in ("real_mse_vs_nec.png", "real_beyond_range.png"):
        assert (root / "reports" / "figures" / name).stat().st_size > 1000

    code = cli_main(["real", "evaluate", "--data-dir", str(root / "recordings"), "--models", str(root / "models"), "--json"])
    output = json.loads(capsys.readouterr().out)
    assert code == 0 and set(output) == {"stitch", "stretch"}  # each split's models apart, never pooled
    assert set(output["stitch"]) == {"mlp", "ec_curve"} and set(output["stitch"]["ec_curve"]) == {"0", "1"}
    for split in ("stitch", "stretch"):
        scored = output[split]["mlp"]["1"]
        assert scored["models"] == 2 and len(scored["per_textile"]) == 8  # 2 seeds, every recording
        # each model saw 4 of the 8 textiles: 2 × 4 unseen and 2 × 4 seen (model, textile) pairs
        assert scored["unseen"]["pairs"] == 8 and scored["seen"]["pairs"] == 8
        runs = [json.loads((root / "results" / split / "mlp/1" / f"{s}.json").read_text()) for s in (0, 1)]
        expected = np.mean([value for run in runs for value in run["per_textile"].values()])
        assert scored["unseen"]["mse_mean"] == pytest.approx(expected, rel=1e-5)  # the split's own test scores
        for textile in scored["per_textile"]:
            shares = [run["beyond_fraction"][textile] for run in runs if textile in run["beyond_fraction"]]
            if len(shares) == 2:  # a textile both seeds held out
                assert scored["per_textile"][textile]["beyond_fraction_mean"] == pytest.approx(np.mean(shares))
            low, high = scored["per_textile"][textile]["relative_strain_range"]
            assert 0.0 == low < 1.0 < high
    assert output["stitch"]["mlp"]["1"]["unseen"] != output["stretch"]["mlp"]["1"]["unseen"]
    # by default a table: one row per (split, model, n_EC), the numbers --json gives
    assert cli_main(["real", "evaluate", "--data-dir", str(root / "recordings"), "--models", str(root / "models")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["split", "model", "n_EC", "models"] and set(lines[1]) <= {"─", " "}
    rows = {tuple(line.split()[:3]): line.split() for line in lines[2:]}
    assert len(rows) == 2 * 2 * 2  # split × model × n_EC
    row = rows[("stitch", "mlp", "1")]
    assert row[3:6] == ["2", f"{output['stitch']['mlp']['1']['unseen']['mse_mean']:.3f}", "8"]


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


def _trained_looking_correction(beyond: str) -> RealForceModule:
    """An ec_curve module with random (non-zero) correction weights and a training range of u ≤ 1.2."""
    torch.manual_seed(3)
    module = build_module("ec_curve", 2, (8, 8), 1e-2, sigma_max=180.0, beyond=beyond, fade_width=0.25)
    torch.nn.init.normal_(module.network[-1].weight)
    u = torch.linspace(0.0, 1.2, 50).unsqueeze(-1)
    module.fit_normalisers(u, torch.ones(50), torch.full((50,), 0.1), u[:, 0].double())
    return module


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_correction_is_bounded_beyond_the_training_range(sign):
    u = torch.tensor([[0.6], [1.2], [1.3], [2.0], [40.0]])
    modules = {beyond: _trained_looking_correction(beyond) for beyond in ("free", "hold", "fade", "base")}
    for module in modules.values():  # a correction of either sign at the edge of the range
        module.network[-1].bias.data += sign * 0.05 - module.correction(torch.tensor([[1.2]])) / (180.0 * 1.2)
    free, held, faded, based = (modules[b].correction(u) for b in ("free", "hold", "fade", "base"))
    edge = held[1]
    assert torch.sign(edge) == sign and torch.equal(held[:2], free[:2]) and torch.equal(faded[:2], free[:2])  # within
    assert torch.equal(based[:2], free[:2]) and torch.equal(based[2:], torch.zeros(3))  # base: no correction past it
    assert torch.equal(held[2:], edge.expand(3))  # hold: the value at the edge, however far
    assert abs(free[-1] - edge) > 10 * abs(edge)  # free: the network extrapolates unbounded
    if sign > 0:  # fade holds a positive correction: dropping it would make the force fall
        assert torch.equal(faded[2:], edge.expand(3))
    else:  # and takes a negative one to zero over 0.25 in u, which only steepens the rising curve
        torch.testing.assert_close(faded[2:], torch.stack([edge * (1 - 0.1 / 0.25), edge * 0, edge * 0]))


def test_the_training_range_is_stored_with_the_model(tmp_path):
    module = _trained_looking_correction("hold")
    assert module.train_range.tolist() == [0.0, pytest.approx(1.2)]
    restored = build_module("ec_curve", 2, (8, 8), 1e-2, sigma_max=180.0, beyond="hold", fade_width=0.25)
    restored.load_state_dict(module.state_dict())
    assert torch.equal(restored.train_range, module.train_range)


@pytest.mark.parametrize("tail", ["tangent", "curvature"])
def test_trained_on_truncated_curves_it_stays_near_its_reference_beyond_the_cut(tiny_project, tail):
    from elastic_context.config import TrainRealConfig
    from elastic_context.data import real_samples as rs
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.training.real import train_and_evaluate

    root, _ = tiny_project
    textiles, meta = read_dataset(root / "dataset.h5")
    sigma_max = float(meta["sigma_max"])
    cfg = TrainRealConfig(epochs=200, batch_size=4096, ec_curve_tail=tail)
    result = train_and_evaluate(textiles, sigma_max, cfg, "ec_curve", 2, 0, "stitch", train_max_relative_strain=1.0)
    assert result.train_range[1] <= 1.0
    test = [t for t in textiles if t.sample_id in result.test_textiles]

    def beyond_mse(predict):
        _, u, errors = rs.frame_errors(test, predict, 2, sigma_max)
        return rs.range_scores(u, errors, result.train_range[1])

    model = beyond_mse(lambda x, c, t: result.forecaster.predict(x, c, t.step_strain))
    reference = beyond_mse(lambda x, c, t: x.width_m * rs.pchip_reference_stress(t.step_strain, c, 2, sigma_max, tail))
    assert model["beyond_frames"] > model["within_frames"]  # the synthetic curves reach u ≈ 1.4–5: most lie past the cut
    assert model["beyond_mse"] <= 1.1 * reference["beyond_mse"]
    assert model == result.range_scores["model"]


def test_the_curvature_tail_continues_the_cubic_with_its_end_curvature_and_stays_monotone():
    from elastic_context.data import real_samples as rs
    from elastic_context.data.real_records import Trial

    # EC points of σ = 100·ε², σ_max = 100: ε_i = sqrt(σ_i/100)
    stresses = np.array([50.0, 100.0])
    context = Trial("video2", 0.05, 0, np.array([0.0, 1.0]), np.array([0.0, 100.0]), {2: stresses / np.sqrt(stresses / 100)},
                    np.zeros(3), np.zeros(3))
    strain = np.array([0.5, 1.0, 1.5, 3.0])
    tangent = rs.pchip_reference_stress(strain, context, 2, 100.0, "tangent")
    curved = rs.pchip_reference_stress(strain, context, 2, 100.0, "curvature")
    np.testing.assert_allclose(curved[:2], tangent[:2])  # the same cubic up to the last EC point
    assert np.all(curved[2:] > tangent[2:]) and np.all(np.diff(curved) > 0)  # it stiffens, never softens
    # past the last point: the tangent plus ½κΔ² with κ = 200, the curve's own curvature (exact on a quadratic)
    np.testing.assert_allclose(curved[2:] - tangent[2:], 0.5 * 200.0 * np.array([0.5, 2.0]) ** 2)
    one_point = Trial("video2", 0.05, 0, np.array([0.0, 1.0]), np.array([0.0, 100.0]), {1: np.array([100.0])},
                      np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(rs.pchip_reference_stress(strain, one_point, 1, 100.0, "curvature"), 100.0 * strain)


def test_real_evaluate_and_inspect_say_when_a_recording_lies_mostly_beyond_the_training_range(tiny_project, capsys):
    from elastic_context.config import TrainRealConfig
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.training.real import save_model, train_and_evaluate

    root, _ = tiny_project
    textiles, meta = read_dataset(root / "dataset.h5")
    cfg = TrainRealConfig(epochs=5, batch_size=4096)
    result = train_and_evaluate(textiles, float(meta["sigma_max"]), cfg, "ec_curve", 1, 0, "stitch",
                                train_max_relative_strain=0.5)  # trained on the first half of every curve only
    save_model(root / "cut" / "stitch" / "ec_curve" / "1" / "0.pt", result, cfg)

    assert cli_main(["real", "evaluate", "--data-dir", str(root / "recordings"), "--models", str(root / "cut"), "--json"]) == 0
    captured = capsys.readouterr()
    per_textile = json.loads(captured.out)["stitch"]["ec_curve"]["1"]["per_textile"]
    for textile, scores in per_textile.items():
        assert 0.5 < scores["beyond_fraction_mean"] <= 1.0 and scores["mostly_beyond_training_range"] is True
        assert scores["relative_strain_range"][1] > result.train_range[1]
    warnings = [line for line in captured.err.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == len(per_textile) and "beyond the training range of the stitch ec_curve n_EC=1 models" in warnings[0]

    assert cli_main(["real", "inspect", str(root / "recordings"), "--models", str(root / "cut")]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    first = summary["textiles"][0]
    assert first["beyond_training_range"]["stitch ec_curve n_EC=1"] == per_textile[first["sample_id"]]["beyond_fraction_mean"]
    assert first["relative_strain_range"] == per_textile[first["sample_id"]]["relative_strain_range"]
    assert captured.err.count("warning: ") == len(per_textile)


def test_the_cli_cleans_recordings_with_the_projects_params_and_says_which_values(tiny_project, capsys):
    root, _ = tiny_project
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["real"]["exclude_conditioning"] = False  # a params edit: keep video1
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    pipeline = real.load_directory(root / "recordings", RealConfig(source_dir=str(root / "recordings"),
                                                                    exclude_conditioning=False))

    assert cli_main(["real", "inspect", str(root / "recordings")]) == 0  # params.yaml of the working directory
    captured = capsys.readouterr()
    kept = {t["sample_id"]: t["trials_kept"] for t in json.loads(captured.out)["textiles"]}
    assert kept == {t.sample_id: [trial.name for trial in t.trials] for t in pipeline.textiles}
    assert all("video1" in trials for trials in kept.values())
    assert "real settings from params.yaml: " in captured.err and "exclude_conditioning=False" in captured.err

    other = root / "other.yaml"
    other.write_text(yaml.safe_dump({"real": {"sigma_max": 150.0}}))
    assert cli_main(["real", "inspect", str(root / "recordings"), "--params", str(other), "--keep-conditioning"]) == 0
    captured = capsys.readouterr()
    assert f"real settings from {other}; from flags: exclude_conditioning: " in captured.err
    assert "sigma_max=150.0" in captured.err
    at_150 = real.load_directory(root / "recordings", RealConfig(source_dir=str(root / "recordings"), sigma_max=150.0,
                                                                  exclude_conditioning=False))
    first, expected = json.loads(captured.out)["textiles"][0], at_150.textiles[0]
    assert first["sample_id"] == expected.sample_id and "video1" in first["trials_kept"]
    assert first["ec_n_per_m"]["video1"]["1"] == expected.trials[0].ec[1].tolist()  # the EC read at σ_max = 150

    assert cli_main(["real", "inspect", str(root / "recordings"), "--params", str(root / "missing.yaml")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {root / 'missing.yaml'}: no such params file"


def test_real_evaluate_after_a_params_edit_scores_what_the_pipeline_would_clean(tiny_project, capsys):
    from elastic_context.config import TrainRealConfig, load_params
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.training.real import save_model, train_and_evaluate

    root, _ = tiny_project
    textiles, meta = read_dataset(root / "dataset.h5")
    cfg = TrainRealConfig(epochs=2, batch_size=4096)
    save_model(root / "few" / "stitch" / "mlp" / "1" / "0.pt",
               train_and_evaluate(textiles, float(meta["sigma_max"]), cfg, "mlp", 1, 0), cfg)
    write_textile(root / "recordings", "Yarn Solo Garter X", modulus=400.0, n_trials=1)  # only video1
    evaluate = ["real", "evaluate", "--data-dir", str(root / "recordings"), "--models", str(root / "few"), "--json"]

    assert cli_main(evaluate) == 0  # params.yaml as it is: video1 excluded, so the one-trial file is too
    assert "Yarn Solo Garter X" not in json.loads(capsys.readouterr().out)["stitch"]["mlp"]["1"]["per_textile"]
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["real"]["exclude_conditioning"] = False
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    assert cli_main(evaluate) == 0
    scored = json.loads(capsys.readouterr().out)["stitch"]["mlp"]["1"]["per_textile"]
    pipeline = real.load_directory(root / "recordings", load_params(root / "params.yaml").real)
    assert set(scored) == {t.sample_id for t in pipeline.textiles} and "Yarn Solo Garter X" in scored


def test_a_stretch_split_that_leaves_nothing_to_train_on_fails_naming_the_key(tiny_project):
    root, _ = tiny_project
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["train_real"]["stretch_test_textiles"] = 8  # every textile of the tiny dataset
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(ConfigError, match=r"^train_real\.stretch_test_textiles: 8 is not allowed; allowed: fewer than "
                                          r"the dataset's 8 textiles"):
        run_stage(root, "ec_curve", 1, 0, "stretch")
    assert not (root / "metrics").exists() and not (root / "results").exists()


def test_real_plan_gives_each_recording_its_stop_strain_judged_by_the_recorded_force(tiny_project, capsys):
    from elastic_context import planning
    from elastic_context.data import real_samples as rs
    from elastic_context.evaluation import pulling
    from elastic_context.training.real import load_model

    root, _ = tiny_project
    run_stage(root, "ec_curve", 1, 0)
    command = ["real", "plan", "--models", str(root / "models"), "--data-dir", str(root / "recordings"),
               "--force-limit", "1.5", "--model", "ec_curve", "--n-ec", "1", "--seed", "0", "--params", str(root / "params.yaml"),
               "--json"]
    forecaster, payload = load_model(root / "models/stitch/ec_curve/1/0.pt")
    textiles = real.load_directory(root / "recordings", RealConfig(source_dir=str(root / "recordings"))).textiles

    def expected(margin: float, guard: bool) -> dict:
        plans = {}
        for textile in textiles:
            context, targets, _ = rs.test_pairs(textile)
            for target in targets:
                forecast = forecaster.predict(textile, context, target.step_strain)
                u = rs.relative_strain(target.step_strain, context, 1, forecaster.sigma_max)
                reach = pulling.reach_of(u, forecaster.train_range[1]) if guard else None
                plans[f"{textile.sample_id} / {target.name}"] = planning.judge(
                    forecast, target.step_force, target.step_strain, 1.5, margin, reach)
        return plans

    for extra, guard in (([], True), (["--no-range-guard"], False)):
        assert cli_main([*command, "--margin", "0.2", *extra]) == 0
        output = json.loads(capsys.readouterr().out)
        plans = expected(0.2, guard)
        assert set(output["plans"]) == set(plans) and output["margin_n"] == 0.2 and output["margin_from"] == "--margin"
        for name, plan in output["plans"].items():
            assert plan["stop_actions"] == plans[name].stop
            assert plan["judged_by_the_recorded_force"]["violation"] == plans[name].violation
        assert output["range_guard"].startswith("on" if guard else "off")

    # --calibration pull: the margin is calibrated on the model's own calibration pulls, at --alpha
    assert cli_main([*command, "--alpha", "0.5", "--calibration", "pull"]) == 0
    captured = capsys.readouterr()
    output = json.loads(captured.out)
    pulls = payload["calibration_pulls"]
    scores = [planning.margin_score(np.array(p["forecast_n"]), np.array(p["true_n"]), 1.5) for p in pulls]
    margin = planning.calibrated_margin(scores, 0.5)
    assert pulls and output["alpha"] == 0.5 and output["calibration_pulls"] == len(pulls)
    assert output["margin_n"] == (None if math.isinf(margin) else margin) and output["guarantee"] == "of plans"
    assert "inner cross-validation (3 folds)" in output["margin_from"]
    assert "real plan: margin δ = " in captured.err and "at α = 0.5 of plans, from split conformal over" in captured.err
    assert {name: plan["stop_actions"] for name, plan in output["plans"].items()} == {
        name: outcome.stop for name, outcome in expected(margin, True).items()}

    # by default by textile: one score a calibration textile (its first trial the context of each other),
    # at the smallest level its textiles promise where --alpha is not given
    first: dict[str, str] = {}
    for p in pulls:
        first.setdefault(p["textile"], p["trial"].split(" → ")[0])
    textile_scores = [planning.textile_score([(np.array(p["forecast_n"]), np.array(p["true_n"])) for p in pulls
                                              if p["textile"] == t and p["trial"].startswith(f"{c} → ")], 1.5)
                      for t, c in first.items()]
    assert len(textile_scores) == 4  # the tiny dataset's calibration textiles of this run
    for extra, level in (([], 1 / 5), (["--alpha", "0.5"], 0.5)):
        assert cli_main([*command, *extra]) == 0
        captured = capsys.readouterr()
        output = json.loads(captured.out)
        by_textile = planning.textile_margin(textile_scores, level)
        assert (output["guarantee"], output["calibration_textiles"]) == ("of textiles", 4)
        assert output["alpha"] == pytest.approx(level) and output["margin_n"] == pytest.approx(by_textile)
        assert f"at α = {level:.3g} of textiles, from split conformal over the 4 calibration textiles" in captured.err
        assert {name: plan["stop_actions"] for name, plan in output["plans"].items()} == {
            name: outcome.stop for name, outcome in expected(by_textile, True).items()}
    # a level 4 textiles cannot promise: one line that says what they can, exit 2, no plans printed
    assert cli_main([*command, "--alpha", "0.05"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.splitlines()) == 1
    assert "4 calibration textiles cannot promise it" in captured.err and "0.2 at best" in captured.err
    assert "19 textiles would promise 0.05" in captured.err

    # by default a table: the margin, then one row per recording and trial with its stop
    assert cli_main([*command[:-1], "--alpha", "0.5", "--calibration", "pull"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("model stitch/ec_curve n_EC=1 seed 0: force limit 1.5 N, margin δ = ")
    rows = [re.split(r"  +", line) for line in lines[4:]]
    assert len(rows) == len(output["plans"])
    for cells in rows:
        plan = output["plans"][cells[0]]
        assert cells[1:3] == [f"{plan['stop_strain']:.4f}", str(plan["stop_actions"])]
    assert cli_main([*command, "--alpha", "1.5"]) == 2
    assert "--alpha: 1.5 is not allowed" in capsys.readouterr().err
    run_stage(root, "ec_curve", 0, 0)  # n_EC = 0: not a calibrated run
    assert cli_main([*(("0" if part == "1" else part) for part in command)]) == 2  # --n-ec 0
    assert "holds no calibration pulls" in capsys.readouterr().err
    assert cli_main([*command[:3], str(root / "nothing"), *command[4:]]) == 2
    assert "no such model" in capsys.readouterr().err


def test_inner_folds_hold_out_every_training_textile_once_stratified_by_stitch(tiny_project):
    from elastic_context.data import real_samples as rs
    from elastic_context.data.real_dataset import read_dataset

    root, _ = tiny_project
    textiles, _ = read_dataset(root / "dataset.h5")
    folds = rs.inner_folds(textiles, seed=3, folds=2)
    assert sorted(i for fold in folds for i in fold) == sorted(t.sample_id for t in textiles)
    stitch = {t.sample_id: t.stitch for t in textiles}
    for fold in folds:  # 2 textiles per stitch, 2 folds: one of each stitch in each
        assert sorted(stitch[i] for i in fold) == sorted(STITCHES)
    assert rs.inner_folds(textiles, 3, 2) == folds and rs.inner_folds(textiles, 4, 2) != folds


def test_a_runs_calibration_pulls_come_from_its_training_textiles_and_no_test_recording_moves_them(tiny_project):
    import dataclasses

    from elastic_context.config import TrainRealConfig
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.training.real import train_and_evaluate

    root, _ = tiny_project
    textiles, meta = read_dataset(root / "dataset.h5")
    cfg = TrainRealConfig(epochs=5, batch_size=4096)
    first = train_and_evaluate(textiles, float(meta["sigma_max"]), cfg, "ec_curve", 1, 0, calibration_folds=2)
    held = {p["textile"] for p in first.calibration}
    assert held == set(first.train_textiles) and not held & set(first.test_textiles)
    assert {p["fold"] for p in first.calibration} == {0, 1}

    def doubled(textile):  # a test textile recorded anew: every force and its EC twice as high
        trials = tuple(dataclasses.replace(t, step_force=2 * t.step_force, curve_stress=2 * t.curve_stress,
                                           ec={n: 2 * v for n, v in t.ec.items()}) for t in textile.trials)
        return dataclasses.replace(textile, trials=trials)

    changed = [doubled(t) if t.sample_id == first.test_textiles[0] else t for t in textiles]
    again = train_and_evaluate(changed, float(meta["sigma_max"]), cfg, "ec_curve", 1, 0, calibration_folds=2)
    assert again.calibration == first.calibration
    assert again.per_textile[first.test_textiles[0]] != first.per_textile[first.test_textiles[0]]


def test_past_its_range_the_plateau_extension_follows_the_base_curve_and_never_falls_below_the_edge(tiny_project):
    from elastic_context.config import TrainRealConfig
    from elastic_context.data import real_samples as rs
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.training.real import train_and_evaluate

    root, _ = tiny_project
    textiles, meta = read_dataset(root / "dataset.h5")
    sigma_max = float(meta["sigma_max"])
    cfg = TrainRealConfig(epochs=20, batch_size=4096, ec_curve_beyond="plateau", ec_curve_tail="tangent")
    result = train_and_evaluate(textiles, sigma_max, cfg, "ec_curve", 1, 0, train_max_relative_strain=0.6)
    forecaster, u_max = result.forecaster, result.train_range[1]
    with torch.no_grad():  # a clearly positive correction at the edge: dropping it alone would make the force fall
        forecaster.module.network[-1].bias += 0.5
    for textile in (t for t in textiles if t.sample_id in result.test_textiles):
        forecaster.module.beyond = "plateau"
        context, targets, _ = rs.test_pairs(textile)
        strain = targets[0].step_strain
        u = rs.relative_strain(strain, context, 1, sigma_max)
        force = forecaster.predict(textile, context, strain)
        edge = forecaster.predict(textile, context, np.array([u_max * rs.ec_points(context, 1, sigma_max)[0][-1]]))[0]
        cubic = rs.pchip_reference_force(strain, context, textile.width_m, 1, sigma_max)
        beyond = u > u_max
        assert beyond.any() and np.all(force[beyond] >= edge - 1e-6)  # never below the edge: the force does not fall
        assert np.all(np.diff(force[beyond]) >= -1e-6) and cubic[beyond][0] < edge
        np.testing.assert_allclose(force[beyond], np.maximum(cubic[beyond], edge), rtol=1e-5)
        forecaster.module.beyond = "base"  # the base curve itself past the edge: here it falls there
        np.testing.assert_allclose(forecaster.predict(textile, context, strain)[beyond], cubic[beyond], rtol=1e-5)


def test_the_cubics_calibration_pulls_are_its_training_textiles_trial_pairs(tiny_project):
    from elastic_context.data import real_samples as rs
    from elastic_context.data.real_dataset import read_dataset
    from elastic_context.evaluation import pulling

    root, _ = tiny_project
    textiles, meta = read_dataset(root / "dataset.h5")
    train_ids, test_ids = rs.split_textiles(textiles, 0, 1)
    cubic = pulling.cubic_predictor(1, float(meta["sigma_max"]))
    every = pulling.reference_calibration(cubic, textiles, train_ids, 0, "every")
    first = pulling.reference_calibration(cubic, textiles, train_ids, 0, "first")
    trials = {t.sample_id: len(t.trials) for t in textiles}
    assert len(every) == sum(n * (n - 1) or 1 for i, n in trials.items() if i in train_ids)  # ordered pairs
    assert len(first) == sum(max(n - 1, 1) for i, n in trials.items() if i in train_ids)
    named = {p.textile.split(" / ")[0] for p in every + first}
    assert named == set(train_ids) and not named & set(test_ids)
