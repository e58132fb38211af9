"""Sim-to-real: the real-world force models trained on the simulated stretches, tested on real
textiles, and the real-trained ones tested on simulated textiles: pure library, no tracking here.

Runs: for each model and n_EC, one per fold of a cross-validation over the simulated textiles,
stratified over k as train_sim's (`data/sim_graphs.fold_of`, repetition 0), seeded by its fold.
Fold f's model trains on the other folds' textiles with train_real's recipe (`training/real.fit`) and
forecasts
- every real textile, as a real-trained run forecasts its test textiles (first trial the context,
  the others the targets): a real textile is tested by every fold's model, and enters a comparison
  as the mean over them (the verdicts' convention);
- its held-out simulated textiles (their one stretch is context and target).
The reverse direction: each saved real-trained run of the stitch split (data/models/real) forecasts
every simulated textile the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from elastic_context.config import TrainRealConfig
from elastic_context.data import real_samples as rs
from elastic_context.data.real_records import Textile
from elastic_context.data.sim_graphs import fold_of
from elastic_context.data.sim_stretch import stress_scale
from elastic_context.errors import DataError
from elastic_context.training.real import RealForecaster, fit, load_model


@dataclass(frozen=True)
class SimTrainedRun:
    model: str
    n_ec: int
    fold: int
    train_textiles: list[str]
    sim_test_textiles: list[str]
    real_per_textile: dict[str, float]  # force MSE [N²] on each real textile
    real_beyond_fraction: dict[str, float]  # its test frames past the run's training range (u)
    sim_per_textile: dict[str, float]  # on its held-out simulated textiles
    train_range: tuple[float, float]

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def sim_folds(textiles: list[Textile], ks: list[float], folds: int) -> dict[str, int]:
    """{simulated textile: its fold}, stratified over k."""
    if len(ks) < folds:
        raise DataError(f"{len(ks)} simulated textiles are too few for {folds} cross-validation folds (train_sim.folds)")
    assignment = fold_of(ks, 0, folds)
    return {t.sample_id: assignment[k] for t, k in zip(textiles, ks)}


def forecast_mse(forecaster: RealForecaster, textiles: list[Textile]) -> dict[str, float]:
    return rs.per_textile_mse(textiles, lambda x, c, t: forecaster.predict(x, c, t.step_strain))


def beyond_fractions(forecaster: RealForecaster, textiles: list[Textile]) -> dict[str, float]:
    ids, u, _ = rs.frame_errors(textiles, lambda x, c, t: t.step_force, forecaster.n_ec, forecaster.sigma_max)
    u_max = forecaster.train_range[1]
    return {t.sample_id: float(np.mean(u[ids == t.sample_id] > u_max)) for t in textiles}


def train_on_sim(sim: list[Textile], folds: dict[str, int], real: list[Textile], sigma_max: float,
                 cfg: TrainRealConfig, model: str, n_ec: int, fold: int) -> SimTrainedRun:
    """Fold `fold`'s run of `model` at `n_ec`: trained on the other folds' simulated textiles."""
    train = [t for t in sim if folds[t.sample_id] != fold]
    test = [t for t in sim if folds[t.sample_id] == fold]
    forecaster, _ = fit(train, sigma_max, cfg, model, n_ec, fold, f"sim_to_real {model} n_ec {n_ec} sim fold {fold}")
    return SimTrainedRun(model, n_ec, fold, [t.sample_id for t in train], [t.sample_id for t in test],
                         forecast_mse(forecaster, real), beyond_fractions(forecaster, real), forecast_mse(forecaster, test),
                         forecaster.train_range)


def real_model_path(models_dir: str | Path, model: str, n_ec: int, seed: int) -> Path:
    return Path(models_dir) / "stitch" / model / str(n_ec) / f"{seed}.pt"


def real_trained_on_sim(models_dir: str | Path, sim: list[Textile], model: str, n_ec: int, seed: int
                        ) -> dict[str, float]:
    """The saved stitch-split run (model, n_ec, seed) on every simulated textile: force MSE [N²]."""
    forecaster, _ = load_model(real_model_path(models_dir, model, n_ec, seed))
    return forecast_mse(forecaster, sim)


def cubic_mse(textiles: list[Textile], n_ec: int, sigma_max: float) -> dict[str, float]:
    """The no-learning monotone cubic through the EC points on `textiles`: force MSE [N²]."""
    return rs.per_textile_mse(textiles, lambda x, c, t: rs.pchip_reference_force(t.step_strain, c, x.width_m, n_ec,
                                                                                 sigma_max))


def mapping_record(real_sigma_max: float, sim_sigma_max_pa: float, side_m: float, area_m2: float) -> dict:
    """The stress mapping's numbers, as the report states them (data/sim_stretch.py)."""
    return {"real_sigma_max": real_sigma_max, "sim_sigma_max_pa": sim_sigma_max_pa,
            "scale": stress_scale(real_sigma_max, sim_sigma_max_pa), "side_m": side_m,
            "physical_line_stress_at_sigma_max": sim_sigma_max_pa * area_m2 / side_m}


def transfer_runs(sim: list[Textile], ks: list[float], real: list[Textile], sigma_max: float, cfg: TrainRealConfig,
                  folds: int, real_models: str | Path, real_seeds, mapping: dict) -> dict:
    """Every run of the comparison (module docstring) as the record results/sim_to_real.json holds:
    the sim-trained runs of every model, n_EC and fold, the saved real-trained runs on the simulated
    textiles, and the no-learning cubic on them."""
    fold_of_textile = sim_folds(sim, ks, folds)
    tasks = [(model, n_ec, fold) for model in cfg.models for n_ec in cfg.n_ec for fold in range(folds)]
    sim_trained = [train_on_sim(sim, fold_of_textile, real, sigma_max, cfg, model, n_ec, fold).as_dict()
                   for model, n_ec, fold in tqdm(tasks, desc="sim_to_real: sim-trained runs", unit="run")]
    on_sim = {model: {str(n_ec): {str(seed): real_trained_on_sim(real_models, sim, model, n_ec, seed)
                                  for seed in real_seeds} for n_ec in cfg.n_ec} for model in cfg.models}
    return {"mapping": mapping, "sim_folds": fold_of_textile, "real_seeds": list(real_seeds),
            "sim_trained": sim_trained, "real_trained_on_sim": on_sim,
            "cubic_on_sim": {str(n): cubic_mse(sim, n, sigma_max) for n in cfg.n_ec if n >= 1}}
