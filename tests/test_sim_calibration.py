"""Calibration pulls from an inner cross-validation over a run's training textiles
(training/sim_calibration.py, stage calibrate_sim): which textiles each inner model sees, and that
neither a held-out textile nor a test textile reaches the forecasts that calibrate it."""

import dataclasses
import json

import numpy as np
import pytest
import yaml

from elastic_context.config import TrainSimConfig
from elastic_context.data import sim_graphs as sg
from elastic_context.errors import ConfigError, DataError
from elastic_context.reports import pulling
from elastic_context.stages import calibrate_sim as stage
from elastic_context.training.sim_calibration import calibration_forecasts, inner_splits
from test_train_sim import episodes, fake_episode  # noqa: F401 — the fixture of six fake textiles

CFG = TrainSimConfig(epochs=2, batch_size=16, folds=3, val_textiles=1, threads=1)


def test_inner_folds_partition_the_training_textiles_and_each_spans_k():
    train = [20.0, 25.0, 30.0, 40.0, 45.0, 50.0, 60.0, 70.0, 75.0, 80.0, 95.0, 100.0, 119.0]
    splits = inner_splits(train, seed=2, folds=4)
    held_out = [fold for _, fold in splits]
    assert sorted(k for fold in held_out for k in fold) == train  # every training textile held out once
    assert sorted(map(len, held_out)) == [3, 3, 3, 4]
    for inner_train, fold in splits:
        assert sorted(inner_train + fold) == train and not set(inner_train) & set(fold)
    blocks = [train[i:i + 4] for i in range(0, 12, 4)]  # stratified: one of each block of 4 consecutive k
    assert all(len(set(fold) & set(block)) == 1 for fold in held_out for block in blocks)
    assert inner_splits(train, seed=2, folds=4) == splits and inner_splits(train, seed=3, folds=4) != splits
    assert inner_splits(train, seed=2, folds=0) == []
    with pytest.raises(ConfigError, match=r"pull.calibration_folds = 14: a run's 13 training textiles allow 0"):
        inner_splits(train, seed=2, folds=14)


def forecasts_by_k(payload: dict) -> dict[float, list[float]]:
    return {pull["k"]: pull["forecast_n"] for pull in payload["pulls"]}


def test_stage_writes_one_forecast_per_training_textile_and_no_test_or_held_out_data_reaches_it(tmp_path, episodes,
                                                                                               monkeypatch):  # noqa: F811
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"train_sim": CFG.model_dump(mode="json"),
                                                          "pull": {"calibration_folds": 3}}))
    monkeypatch.chdir(tmp_path)
    payload = stage.run(tmp_path / "params.yaml", "ec1", 0, episodes, tmp_path / "calibration")
    assert json.loads((tmp_path / "calibration/ec1/0.json").read_text()) == json.loads(json.dumps(payload))
    train_ks, val_ks, test_ks = sg.split_textiles([20.0, 40.0, 60.0, 80.0, 100.0, 119.0], 0, 3, 1)
    assert (payload["train_ks"], payload["val_ks"], payload["test_ks"]) == (train_ks, val_ks, test_ks)
    assert sorted(forecasts_by_k(payload)) == train_ks  # 3 training textiles, 3 folds: each held out once
    assert all(len(pull["forecast_n"]) == len(pull["true_n"]) == 33 for pull in payload["pulls"])

    textiles = sg.load_textiles(episodes)
    held_out = payload["pulls"][0]["k"]

    def with_force_scaled(ks) -> list[sg.SimTextile]:
        return [dataclasses.replace(t, force=3.0 * t.force) if t.k in ks else t for t in textiles]

    # a test textile's data changes no calibration forecast (nor, so, any margin)
    assert forecasts_by_k(calibration_forecasts(with_force_scaled(test_ks), CFG, 3, "ec1", 0)) == forecasts_by_k(payload)
    # a held-out textile's forces reach the models that train on it, never the one that forecasts it
    changed = forecasts_by_k(calibration_forecasts(with_force_scaled({held_out}), CFG, 3, "ec1", 0))
    assert changed[held_out] == forecasts_by_k(payload)[held_out]
    assert all(changed[k] != forecasts_by_k(payload)[k] for k in train_ks if k != held_out)


def test_the_pull_stage_reads_the_inner_pulls_and_refuses_ones_made_for_other_splits(tmp_path):
    path = tmp_path / "ec1/0.json"
    path.parent.mkdir()
    pulls = [{"k": 40.0, "fold": 1, "kept_epoch": 3, "forecast_n": [0.5, 1.0], "true_n": [0.6, 1.2]}]
    path.write_text(json.dumps({"train_ks": [20.0, 40.0], "pulls": pulls}))
    (pull,) = pulling.inner_fold_pulls(path, 0, [20.0, 40.0], np.array([0.01, 0.02]))
    assert (pull.seed, pull.textile) == (0, "k40 (inner fold 1)")
    np.testing.assert_array_equal(pull.forecast, [0.5, 1.0])
    np.testing.assert_array_equal(pull.truth, [0.6, 1.2])
    with pytest.raises(DataError, match=r"0.json: made for other splits than seed 0's training textiles now; rerun"):
        pulling.inner_fold_pulls(path, 0, [20.0, 60.0], np.array([0.01, 0.02]))
    with pytest.raises(DataError, match=r"1.json: missing \(rerun `dvc repro calibrate_sim`\)"):
        pulling.inner_fold_pulls(tmp_path / "ec1/1.json", 1, [20.0], np.array([0.01]))
