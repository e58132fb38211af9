"""Saved models scored and planned on a user's own data (`elastic-context real|sim evaluate|plan`):
seen and unseen textiles apart, the share of each textile beyond a model's training range, and the
planned stop under a force limit with its calibrated margin. The CLI parses and prints; this decides."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elastic_context import planning
from elastic_context.data import real_samples as rs
from elastic_context.errors import ConfigError, DataError
from elastic_context.evaluation.pulling import first_context, forecaster_range, reach_of, stored_calibration

MOST = 0.5  # "most of a recording": the share of its frames beyond a model's training range that warns


def frame_u(textile, n_ec: int, sigma_max: float) -> np.ndarray:
    """u of every test frame of a textile (context: its first trial), as the models are scored."""
    context, targets, _ = rs.test_pairs(textile)
    return np.concatenate([rs.relative_strain(t.step_strain, context, n_ec, sigma_max) for t in targets])


def relative_strain_ranges(textiles, sigma_max: float) -> dict[str, list[float]]:
    """Per textile: [min, max] of u = ε/ε(σ_max) over its test frames (the same for every n_EC ≥ 1)."""
    ranges = {}
    for textile in textiles:
        u = frame_u(textile, 1, sigma_max)
        ranges[textile.sample_id] = [float(u.min()), float(u.max())]
    return ranges


def mostly_beyond(beyond: dict[str, dict[str, float]], ranges: dict[str, list[float]]) -> list[str]:
    """One warning per textile most of whose frames lie beyond the training range of the models that
    read an EC (`beyond`: textile → {"<model> n_EC=<n>": fraction, mean over seeds}; n_EC = 0 models,
    whose range is in strain, do not warn)."""
    warnings = []
    for textile, all_fractions in beyond.items():
        fractions = {name: share for name, share in all_fractions.items() if not name.endswith(" n_EC=0")}
        worst = max(fractions, key=fractions.get, default=None)
        if worst is not None and fractions[worst] > MOST:
            warnings.append(f"{textile}: {fractions[worst]:.0%} of its frames lie beyond the training range of the "
                            f"{worst} models (u up to {ranges[textile][1]:.2f}); their forecasts there extrapolate")
    return warnings


def saved_models(directory: str, pattern: str, stage: str) -> list[Path]:
    paths = sorted(Path(directory).glob(pattern))
    if not paths:
        raise DataError(f"{directory}: no trained models ({pattern.replace('*', '<…>')}); run `dvc repro {stage}` first")
    return paths


def real_models(models_dir: str):
    """(forecaster, payload) of every saved train_real model under models_dir."""
    from elastic_context.training.real import load_model

    for path in saved_models(models_dir, "*/*/*/*.pt", "train_real"):
        yield load_model(path)  # a file that is not a model of this version: DataError naming it


def model_beyond_fraction(forecaster, textiles) -> dict[str, float]:
    """Per textile: the share of its test frames beyond the forecaster's training range."""
    u_max = forecaster.train_range[1]
    return {t.sample_id: float(np.mean(frame_u(t, forecaster.n_ec, forecaster.sigma_max) > u_max)) for t in textiles}


def beyond_fractions(textiles, models_dir: str) -> dict[str, dict[str, float]]:
    """Per textile and saved (split, model, n_EC): the share of its test frames beyond the models'
    training range, mean over the saved seeds (each split's models apart: their ranges differ)."""
    shares: dict[str, dict[str, list[float]]] = {t.sample_id: {} for t in textiles}
    for forecaster, meta in real_models(models_dir):
        for textile_id, share in model_beyond_fraction(forecaster, textiles).items():
            shares[textile_id].setdefault(f"{meta['split']} {forecaster.model} n_EC={forecaster.n_ec}", []).append(share)
    return {t: {name: float(np.mean(values)) for name, values in sorted(f.items())} for t, f in shares.items()}


def seen_and_unseen(runs: list[tuple[dict[str, dict[str, float]], set[str]]], **extra) -> dict:
    """One saved model per entry of `runs`: (its scores per textile id → {metric: value}, the ids it
    was trained on). A textile is *seen* by a model when it was among that model's training
    textiles; `unseen` aggregates only the (model, textile) pairs that were not, so it is the one
    number to read as generalisation."""
    metrics = sorted(next(iter(runs[0][0].values())))

    def aggregate(pairs: list[dict[str, float]]) -> dict | None:
        if not pairs:
            return None
        return {**{f"{m}_mean": float(np.mean([p[m] for p in pairs])) for m in metrics}, "pairs": len(pairs)}

    textiles = list(runs[0][0])
    return {
        "models": len(runs),
        "unseen": aggregate([s[t] for s, seen in runs for t in s if t not in seen]),
        "seen": aggregate([s[t] for s, seen in runs for t in s if t in seen]),
        "per_textile": {t: {**{f"{m}_mean": float(np.mean([s[t][m] for s, _ in runs])) for m in metrics},
                            "seen_in_training_by": sum(t in seen for _, seen in runs)} for t in textiles},
        **extra,
    }


def evaluate_real(textiles, models_dir: str, sigma_max: float) -> tuple[dict, list[str]]:
    """(split → model → n_EC → scores, warnings): every saved real model on `textiles`, seen and
    unseen apart, with each textile's share of frames beyond the models' training range."""
    runs: dict[tuple[str, str, int], list] = {}
    for forecaster, meta in real_models(models_dir):
        scores = rs.per_textile_mse(textiles, lambda x, c, t: forecaster.predict(x, c, t.step_strain))
        beyond = model_beyond_fraction(forecaster, textiles)
        runs.setdefault((meta["split"], forecaster.model, forecaster.n_ec), []).append(
            ({tid: {"mse": value, "beyond_fraction": beyond[tid]} for tid, value in scores.items()},
             set(meta["train_textiles"])))
    same_trial = [t.sample_id for t in textiles if rs.test_pairs(t)[2]]
    ranges = relative_strain_ranges(textiles, sigma_max)
    output: dict[str, dict] = {}
    beyond_by_textile: dict[str, dict[str, float]] = {t: {} for t in ranges}
    for (split, model, n_ec), seeds in sorted(runs.items()):
        scored = seen_and_unseen(seeds, same_trial_context=same_trial)
        for textile, values in scored["per_textile"].items():
            values["relative_strain_range"] = ranges[textile]
            values["mostly_beyond_training_range"] = values["beyond_fraction_mean"] > MOST
            beyond_by_textile[textile][f"{split} {model} n_EC={n_ec}"] = values["beyond_fraction_mean"]
        output.setdefault(split, {}).setdefault(model, {})[str(n_ec)] = scored
    return output, mostly_beyond(beyond_by_textile, ranges)


def evaluate_sim(textiles, models_dir: str, episodes: str) -> dict:
    """variant → scores: every saved EC-GNN rolled out on `textiles`, seen and unseen apart."""
    from elastic_context.training.sim import load_model, rollout_errors

    runs: dict[str, list] = {}
    for path in saved_models(models_dir, "*/*.pt", "train_sim"):
        module, meta = load_model(path)  # a file that is not a model of this version: DataError naming it
        if not np.array_equal(module.edge_index.numpy(), textiles[0].edges):
            raise DataError(f"{path}: trained on another mesh than the episodes in {episodes} "
                            "(simulate.n_coarse); simulate these episodes with the model's params")
        force, graph, _ = rollout_errors(module, textiles, meta["variant"])
        scores = {f"{t.k:g}": {"force_mse": float(f), "graph_mse": float(g)} for t, f, g in zip(textiles, force, graph)}
        runs.setdefault(meta["variant"], []).append((scores, {f"{k:g}" for k in meta["train_ks"]}))
    return {variant: seen_and_unseen(seeds, units={"force_mse": "N^2", "graph_mse": "m^2"})
            for variant, seeds in runs.items()}


def plan_output(forecast, truth, actions, limit: float, margin: float, unit: str, reach: int | None = None) -> dict:
    """One planned pull and how the recorded force judges it."""
    outcome = planning.judge(forecast, truth, actions, limit, margin, reach)
    stop = outcome.stop
    return {"stop_actions": stop, f"stop_{unit}": float(actions[stop - 1]) if stop else 0.0,
            "forecast_n": [round(float(f), 4) for f in forecast],
            "judged_by_the_recorded_force": {"violation": outcome.violation, "efficiency": outcome.efficiency,
                                             f"furthest_safe_{unit}": float(actions[outcome.best - 1]) if outcome.best else 0.0}}


def sim_calibration_margin(path: Path, variant: str, seed: int, limit: float, alpha: float) -> tuple[float, int]:
    """(δ, pulls) at `limit` and `alpha` from the calibration pulls the pull stage stored for run
    (variant, seed) (reports/pull_detail.json)."""
    if not path.is_file():
        raise DataError(f"{path}: missing (the pull stage writes it: dvc repro pull); or plan with --margin")
    pulls = json.loads(path.read_text(encoding="utf-8")).get("calibration", {}).get(variant, {}).get(str(seed))
    if not pulls:
        raise DataError(f"{path}: no calibration pulls of variant {variant!r}, seed {seed}")
    scores = [planning.margin_score(np.array(p["forecast_n"]), np.array(p["true_n"]), limit) for p in pulls]
    return planning.calibrated_margin(scores, alpha), len(pulls)


def real_margin(payload: dict, path: Path, force_limit: float, alpha: float | None, margin: float | None,
                calibration: str = "pull") -> tuple[float, dict]:
    """(δ, where it came from) for a real plan: `margin` as given, else split conformal at `alpha` and
    the limit over the calibration the model file holds: its pulls (`calibration="pull"`, α 0.05 where
    None), or one score a calibration textile over the pulls a test textile gets (`"textile"`, α the
    smallest level those textiles promise where None; a level they cannot promise is a ConfigError)."""
    if margin is not None:
        return margin, {"alpha": None, "guarantee": None, "margin_from": "--margin"}
    pulls = payload["calibration_pulls"]
    if not pulls:
        raise DataError(f"{path}: holds no calibration pulls (train_real.calibrated_splits and calibrated_n_ec list "
                        "the calibrated runs); add this run to them, or plan with --margin")
    textiles = len({p["textile"] for p in pulls})
    inner = f"an inner cross-validation ({payload['calibration_folds']} folds) over its {textiles} training textiles"
    if calibration == "textile":
        by_textile = first_context(stored_calibration(payload, 0))
        level = planning.smallest_level(len(by_textile)) if alpha is None else alpha
        scores = [planning.textile_score([(p.forecast, p.truth) for p in group], force_limit) for group in by_textile.values()]
        try:
            delta = planning.textile_margin(scores, level)
        except ConfigError as error:
            raise ConfigError(f"--alpha: {error}; omit --alpha for the smallest, or plan with --calibration pull") from None
        return delta, {"alpha": level, "guarantee": "of textiles", "calibration_textiles": len(by_textile),
                       "margin_from": f"split conformal over the {len(by_textile)} calibration textiles of {path} (one "
                                      f"score a textile, its first trial as context): {inner}"}
    level = 0.05 if alpha is None else alpha
    scores = [planning.margin_score(np.asarray(p["forecast_n"]), np.asarray(p["true_n"]), force_limit) for p in pulls]
    return planning.calibrated_margin(scores, level), {
        "alpha": level, "guarantee": "of plans", "calibration_pulls": len(pulls),
        "margin_from": f"split conformal over {len(pulls)} calibration pulls of {path}: {inner}"}


def plan_real(forecaster, textiles, force_limit: float, margin: float, guard: bool) -> dict[str, dict]:
    """"<textile> / <trial>" → plan: each recording's context trial forecasting each other trial,
    stopped at the model's training range where `guard`."""
    range_of = forecaster_range(forecaster)
    plans = {}
    for textile in textiles:
        context, targets, _ = rs.test_pairs(textile)
        for target in targets:
            forecast = forecaster.predict(textile, context, target.step_strain)
            reach = reach_of(*range_of(context, target.step_strain))
            plan = plan_output(forecast, target.step_force, target.step_strain, force_limit, margin, "strain",
                               reach if guard else None)
            plan["range_edge_strain"] = float(target.step_strain[reach - 1]) if reach else 0.0
            plan["stopped_at_range_edge"] = (guard and plan["stop_actions"]
                                             < planning.planned_stop(forecast, force_limit, margin))
            plans[f"{textile.sample_id} / {target.name}"] = plan
    return plans
