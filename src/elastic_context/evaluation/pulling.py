"""Force-limited pulling on the forecasts (planning.py): pulls, per limit and target rate α the
calibrated margin, how the plans fare on the unseen textiles, and the verdicts on them. The GNNs'
pulls come from evaluation/rollouts.py (the one module here that loads a model); the words are
reports/pulling.py's.

A *pull* is one model's forecast of one textile with that textile's true force. Calibration pulls
set the margin; test pulls (the unseen test textiles) are judged with it. On the simulated textiles
the calibration is cross-conformal (`cross_calibration`, docs/pulling.md): the runs of one variant
are the folds of a cross-validation over the textiles, so every run's forecasts of textiles it never
trained on (its validation textiles, and its test textiles) are calibration pulls for the *other*
runs' plans, at no extra training. Seed s's margin is calibrated on every such pull except those of
the textiles seed s is tested on, with the score at seed s's own limit, so no test textile's
forecast or force enters its own margin. What does enter: the other runs trained on seed s's test
textiles. That is the dependence of cross-conformal prediction and CV+ (Vovk 2015; Barber et al.
2021), whose guarantee is a violation rate of at most 2α rather than α; the report tests the
measured rate against the bar.

Two guarantees, on the same test plans. *Of plans* (the pull-level margin, `alpha<α>`): the
conformal rank is taken over calibration pulls as if a textile's pulls were independent. *Of
textiles* (`textile<α>`, `textile_min`): one score per calibration textile, over the pulls a test
textile gets (its first trial as the context of each other: `first_context`), and the conformal
rank over textiles (planning.textile_margin), so that a new textile is *violated*, any of its
plans at a limit over it, with probability at most α. m calibration textiles promise no level
below 1/(m + 1): where every α asked for is out of reach, the plan runs at that smallest level
(`textile_min`) and says so.

Every verdict is a test on the distinct test textiles (elastic_context/stats/verdicts.py): a violation
rate exceeds its bar only when the exact binomial test and a bootstrap over textiles both say so;
a median efficiency carries an interval that resamples textiles; one model reaches further than
another when the signed-rank test on per-textile mean efficiencies says so. The plans of one
textile (its seeds, limits and target trials) are never counted as independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elastic_context import planning
from elastic_context.stats import verdicts
from elastic_context.data import real_samples as rs


@dataclass(frozen=True)
class Pull:
    seed: int
    textile: str
    actions: np.ndarray   # a_1 … a_T: gripper displacement [m] (simulated) or strain (real)
    forecast: np.ndarray  # force at each action [N]
    truth: np.ndarray
    reach: int | None = None  # leading actions within the model's training range (the range guard); None: no range


GUARDED = "_guarded"  # the suffix of a plan's key with the range guard
TEXTILE_MIN = "textile_min"  # the textile-level plan at the smallest level its calibration textiles promise


def alpha_key(alpha: float) -> str:
    return f"alpha{alpha:g}"


def textile_key(alpha: float) -> str:
    return f"textile{alpha:g}"


def is_textile_plan(key: str) -> bool:
    return key.startswith("textile")


def first_context(pulls: list[Pull]) -> dict[str, list[Pull]]:
    """{calibration textile: its pulls as a test textile gets them}: a real pull is named "<textile> /
    <context> → <target>", and a textile keeps those whose context is its first pull's (its first
    trial: `real_samples.calibration_pairs` lists that trial's pairs first), one a target trial as
    `real_pulls` makes of a test textile; a simulated pull (one a run and textile) is kept as it is."""
    grouped: dict[str, list[tuple[str, Pull]]] = {}
    for pull in pulls:
        textile, _, trials = pull.textile.partition(" / ")
        grouped.setdefault(textile, []).append((trials.split(" → ")[0], pull))
    return {textile: [pull for context, pull in items if context == items[0][0]] for textile, items in grouped.items()}


def sim_textile_calibration(test: list[Pull], folds: int) -> dict[int, dict[str, list[Pull]]]:
    """Per seed s, its calibration textiles on the simulated side: the other seeds of its fold
    repetition (s // folds) test every other textile once, and that out-of-fold test pull, the one a
    test textile gets, is the textile's (cross-conformal, as the pull-level margin's)."""
    out: dict[int, dict[str, list[Pull]]] = {}
    for seed in sorted({p.seed for p in test}):
        own = {p.textile for p in test if p.seed == seed}
        out[seed] = {p.textile: [p] for p in test
                     if p.seed // folds == seed // folds and p.seed != seed and p.textile not in own}
    return out


def textile_units(rows: list[dict]) -> list[tuple[str, bool]]:
    """(textile, violated) per seed, limit and test textile: the unit of the textile guarantee, violated
    when any of the textile's plans there exceeds the limit."""
    units: dict[tuple, bool] = {}
    for row in rows:
        key = (row["seed"], row["limit_n"], textile_of(row))
        units[key] = units.get(key, False) or bool(row["violation"])
    return [(textile, violated) for (_seed, _limit, textile), violated in units.items()]


def plan_rows(test: list[Pull], limit_of, margin_of, guard: bool = False) -> list[dict]:
    """Each test pull planned with its seed's margin (`margin_of(seed)`) under its seed's limit
    (`limit_of(seed)`), with the range guard where `guard`, judged; `edge` marks a plan the guard
    stopped at its range edge."""
    rows = []
    for pull in test:
        limit, margin = limit_of(pull.seed), margin_of(pull.seed)
        reach = pull.reach if guard else None
        outcome = planning.judge(pull.forecast, pull.truth, pull.actions, limit, margin, reach)
        edge = reach is not None and outcome.stop < planning.planned_stop(pull.forecast, limit, margin)
        rows.append({"seed": pull.seed, "textile": pull.textile, "limit_n": limit,
                     "stop": outcome.stop, "best": outcome.best, "violation": outcome.violation,
                     "efficiency": outcome.efficiency, "edge": edge})
    return rows


def summarise(rows: list[dict]) -> dict:
    violations = sum(row["violation"] for row in rows)
    units = textile_units(rows)
    return {"pairs": len(rows), "violations": violations, "violation_rate": violations / len(rows),
            "median_efficiency": float(np.median([row["efficiency"] for row in rows])),
            "textile_units": len(units), "violated_textiles": sum(violated for _t, violated in units)}


def textile_levels(textile_calibration: dict[int, dict[str, list[Pull]]], seeds, alphas) -> tuple[dict, int]:
    """({plan key: level} of the textile guarantee, the fewest calibration textiles of a seed): each α
    the fewest promise, and `textile_min` at 1/(m + 1) where the smallest α asked for is out of reach."""
    m = min(len(textile_calibration.get(seed, {})) for seed in seeds)
    if not m:
        return {}, 0
    levels = {textile_key(alpha): alpha for alpha in alphas if planning.textiles_needed(alpha) <= m}
    if min(alphas) < planning.smallest_level(m):
        levels[TEXTILE_MIN] = planning.smallest_level(m)
    return levels, m


def evaluate_model(calibration: dict[int, list[Pull]], test: list[Pull], limits: dict[str, dict[int, float]],
                   alphas: list[float], guard: bool = False,
                   textile_calibration: dict[int, dict[str, list[Pull]]] | None = None) -> dict:
    """{limit name: {"uncalibrated" | alpha key | "alpha_min" | textile key: {margins_n, margin_n, rows,
    summary…}}} for one model; `calibration` holds each seed's calibration pulls (none: uncalibrated
    plans only), `textile_calibration` each seed's calibration textiles ({textile: its pulls}; none:
    no textile-level plans). `guard` adds each plan with the range guard as `<key>_guarded`.

    Seed s's pull-level margin is split conformal over its calibration pulls' scores at seed s's limit
    (`margins_n`, per seed; `margin_n`, their median, is what the tables show). `alpha_min` is the
    smallest rate the calibration pulls certify, 1 / (n + 1) with n the fewest pulls of a seed,
    where that is above the smallest α asked for (n pulls certify no α below it: their margin is
    infinite). Its textile-level margin is the conformal quantile over its calibration textiles'
    scores (module docstring), at the levels `textile_levels` gives."""
    seeds = sorted({pull.seed for pull in test})
    n = min((len(calibration.get(seed, [])) for seed in seeds), default=0) if calibration else 0
    levels = {alpha_key(alpha): alpha for alpha in alphas} if calibration else {}
    if levels and n and 1 / (n + 1) > min(alphas):
        levels["alpha_min"] = 1 / (n + 1)
    by_textile, m = textile_levels(textile_calibration, seeds, alphas) if textile_calibration and alphas else ({}, 0)
    out = {}
    for name, by_seed in limits.items():
        scores = {seed: [planning.margin_score(p.forecast, p.truth, by_seed[seed]) for p in calibration.get(seed, [])]
                  for seed in seeds}
        plans = {"uncalibrated": (dict.fromkeys(seeds, 0.0), None)} | {
            key: ({seed: planning.calibrated_margin(scores[seed], alpha) for seed in seeds}, alpha)
            for key, alpha in levels.items()}
        if by_textile:
            textile_scores = {seed: [planning.textile_score([(p.forecast, p.truth) for p in pulls], by_seed[seed])
                                     for pulls in textile_calibration[seed].values()] for seed in seeds}
            plans |= {key: ({seed: planning.textile_margin(textile_scores[seed], level) for seed in seeds}, level)
                      for key, level in by_textile.items()}
        out[name] = {}
        for guarded in (False, True) if guard else (False,):
            for key, (margins, alpha) in plans.items():
                rows = plan_rows(test, by_seed.__getitem__, margins.__getitem__, guarded)
                out[name][key + GUARDED * guarded] = {
                    "alpha": alpha, "guarded": guarded, "margin_n": float(np.median(list(margins.values()))),
                    "margins_n": margins, "calibration_pulls": n, "calibration_textiles": m if is_textile_plan(key) else None,
                    **summarise(rows), "stopped_at_edge": sum(row["edge"] for row in rows), "rows": rows}
    return out


def textile_of(row: dict) -> str:
    """The independent unit of a plan: its textile (a real pull's name is "<textile> / <trial>")."""
    return row["textile"].split(" / ")[0]


def textile_efficiency(rows: list[dict]) -> dict[str, float]:
    """Each textile's mean efficiency over its plans (seeds, limits, target trials)."""
    return verdicts.per_textile((textile_of(row), row["efficiency"]) for row in rows)


def efficiency_verdict(a_rows: list[dict], b_rows: list[dict], alpha: float) -> verdicts.Verdict:
    """Whether model a's plans reach further than b's: the signed-rank test, two-sided, on the
    per-textile mean efficiencies (a − b); *better*: a reaches further."""
    return verdicts.compare(textile_efficiency(a_rows), textile_efficiency(b_rows), alpha, log=False)


def rate_verdict(rows: list[dict], target: float, alpha: float) -> verdicts.RateVerdict:
    """The plans' violation rate against `target`, plans as its trials (clustered by textile)."""
    return verdicts.violation_rate([(textile_of(row), row["violation"]) for row in rows], target, alpha)


def textile_rate_verdict(rows: list[dict], target: float, alpha: float) -> verdicts.RateVerdict:
    """The share of violated test textiles (per seed and limit: `textile_units`) against `target`."""
    return verdicts.violation_rate(textile_units(rows), target, alpha)


def efficiency_bar(rows: list[dict], bar: float) -> verdicts.EfficiencyVerdict:
    return verdicts.median_efficiency([(textile_of(row), row["efficiency"]) for row in rows], bar)


def declared(results: dict[str, dict]) -> dict:
    """The scalars DVC tracks: per model and α, the violation rate and the median efficiency over
    every (limit, test pull) plan, with the counts they rest on (violations, plans, textiles)."""
    out = {}
    for model, by_limit in results.items():
        out[model] = {}
        for key in next(iter(by_limit.values())):
            rows = [row for plans in by_limit.values() for row in plans[key]["rows"]]
            summary = summarise(rows)
            out[model][key] = {"violation_rate": summary["violation_rate"], "efficiency": summary["median_efficiency"],
                               "violations": summary["violations"], "plans": summary["pairs"],
                               "textiles": len({textile_of(row) for row in rows}),
                               "violated_textiles": summary["violated_textiles"], "textile_units": summary["textile_units"]}
    return out


def json_ready(value):
    """`value` with every infinite margin as None (JSON has no infinity): "never pulls"."""
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def cross_calibration(validation: list[Pull], test: list[Pull]) -> dict[int, list[Pull]]:
    """Per seed s, its calibration pulls (module docstring): every run's forecasts of textiles it
    never trained on (`validation` and `test` pulls), less those of the textiles seed s is tested on."""
    tested: dict[int, set[str]] = {}
    for pull in test:
        tested.setdefault(pull.seed, set()).add(pull.textile)
    return {seed: [pull for pull in validation + test if pull.textile not in textiles]
            for seed, textiles in sorted(tested.items())}


def real_pulls(predict, textiles, test_ids, seed: int, range_of=None) -> list[Pull]:
    """One pull per target trial of each test textile: `predict(textile, context, strain)` forecasts
    the force at the trial's 33 strains from the textile's context trial (the pairs the n_EC table
    scores), against the recorded force. The actions are the strains. `range_of(context, strain)`,
    where given, is the range variable u of each action and the largest u the model trained on
    (its reach: the range guard)."""
    by_id = {t.sample_id: t for t in textiles}
    pulls = []
    for sample_id in test_ids:
        textile = by_id[sample_id]
        context, targets, _ = rs.test_pairs(textile)
        for target in targets:
            reach = None if range_of is None else reach_of(*range_of(context, target.step_strain))
            pulls.append(Pull(seed, f"{sample_id} / {target.name}", target.step_strain,
                              np.asarray(predict(textile, context, target.step_strain), dtype=float), target.step_force,
                              reach))
    return pulls


def reference_calibration(predict, textiles, train_ids, seed: int, contexts: str) -> list[Pull]:
    """A no-learning reference's calibration pulls: the seed's training textiles as they are, each
    pull a (context, target) pair of one textile's trials, the same pairs a learned run's
    calibration makes of its held-out textiles (`training.real.calibration_pulls`): every ordered
    pair (`contexts="every"`) or the first trial as context ("first"): `real_samples.calibration_pairs`."""
    by_id = {t.sample_id: t for t in textiles}
    return [Pull(seed, f"{textile.sample_id} / {context.name} → {target.name}", target.step_strain,
                 np.asarray(predict(textile, context, target.step_strain), dtype=float), target.step_force)
            for textile in (by_id[i] for i in train_ids) for context, target in rs.calibration_pairs(textile, contexts)]


def reach_of(u: np.ndarray, u_max: float) -> int:
    """The leading actions whose u lies within the training range (u ≤ u_max)."""
    beyond = np.flatnonzero(np.asarray(u, dtype=float) > u_max)
    return int(beyond[0]) if beyond.size else len(u)


def forecaster_range(forecaster):
    """`range_of` for `real_pulls` of a trained real forecaster."""
    u_max = forecaster.train_range[1]
    return lambda context, strain: (rs.relative_strain(strain, context, forecaster.n_ec, forecaster.sigma_max), u_max)


def stored_calibration(payload: dict, seed: int) -> list[Pull]:
    """The calibration pulls a train_real model file holds (training.real.calibration_pulls)."""
    return [Pull(seed, f"{p['textile']} / {p['trial']}", np.asarray(p["strain"]), np.asarray(p["forecast_n"]),
                 np.asarray(p["true_n"])) for p in payload["calibration_pulls"]]


CUBIC = "monotone cubic"


def cubic_predictor(n_ec: int, sigma_max: float):
    """The monotone cubic through the context's EC points (no learning), as a predictor."""
    return lambda textile, context, strain: rs.pchip_reference_force(strain, context, textile.width_m, n_ec, sigma_max)


def real_limits(textiles, train_ids_by_seed: dict[int, list[str]], percentiles) -> dict[str, dict[int, float]]:
    """Per seed, percentiles of the largest recorded force of the training textiles' trials [N]."""
    by_id = {t.sample_id: t for t in textiles}
    return {f"p{q:g} of training peak force": {
        seed: float(np.percentile([float(trial.step_force.max()) for i in ids for trial in by_id[i].trials], q))
        for seed, ids in train_ids_by_seed.items()} for q in percentiles}


def headline_plan(plans_of_a_limit: dict, alphas) -> str:
    """The plan a table leads with: the smallest α asked for where its margin is finite, else the
    smallest rate the calibration pulls certify."""
    first = alpha_key(min(alphas))
    if not math.isinf(plans_of_a_limit[first]["margin_n"]) or "alpha_min" not in plans_of_a_limit:
        return first
    return "alpha_min"


def all_rows(by_limit: dict, key: str) -> list[dict]:
    """Every plan of one model at plan `key`, over the limits."""
    return [row for plans in by_limit.values() for row in plans[key]["rows"]]


@dataclass(frozen=True)
class Headline:
    """What the report's sentences and the README's paragraph say of model a against model b at the
    headline plan: a's violation rate and median efficiency tested against the bar, at how many
    limits b's margin is wider, and whether a's plans reach further than b's (per-textile test)."""

    key: str
    rate: verdicts.RateVerdict
    efficiency: verdicts.EfficiencyVerdict
    wider: int  # limits at which b's margin is wider than a's
    reach: verdicts.Verdict  # a's per-textile mean efficiency against b's, over the limits


def headline(results: dict[str, dict], a: str, b: str, alphas, bar_rate: float, bar_efficiency: float,
             alpha: float = 0.05) -> Headline:
    limits = list(results[a])
    key = headline_plan(results[a][limits[0]], alphas)
    rows = all_rows(results[a], key)
    wider = sum(results[b][name][key]["margin_n"] > results[a][name][key]["margin_n"] for name in limits)
    return Headline(key, rate_verdict(rows, bar_rate, alpha), efficiency_bar(rows, bar_efficiency), wider,
                    efficiency_verdict(rows, all_rows(results[b], key), alpha))


@dataclass(frozen=True)
class TextileFacts:
    """One model's textile-level plan at its headline: the level it promises, on how many calibration
    textiles, the share of violated test textiles against that level, the plans' own violation rate
    against it, and the median efficiency against the bar."""

    key: str
    level: float
    calibration_textiles: int
    rate: verdicts.RateVerdict  # violated (seed, limit, test textile) units against the level
    plans: verdicts.RateVerdict  # the same plans counted as plans
    efficiency: verdicts.EfficiencyVerdict


def textile_headline_key(plans_of_a_limit: dict, alphas, guarded: bool = False) -> str | None:
    """The textile-level plan a table leads with: the smallest α asked for where its calibration
    textiles promise it, else the smallest level they promise; None where there is none."""
    suffix = GUARDED * guarded
    for key in (textile_key(min(alphas)) + suffix, TEXTILE_MIN + suffix):
        if key in plans_of_a_limit:
            return key
    return None


def textile_facts(by_limit: dict, alphas, bar_efficiency: float, alpha: float = 0.05,
                  guarded: bool = False) -> TextileFacts | None:
    key = textile_headline_key(next(iter(by_limit.values())), alphas, guarded)
    if key is None:
        return None
    first = next(iter(by_limit.values()))[key]
    rows = all_rows(by_limit, key)
    return TextileFacts(key, first["alpha"], first["calibration_textiles"], textile_rate_verdict(rows, first["alpha"], alpha),
                        rate_verdict(rows, first["alpha"], alpha), efficiency_bar(rows, bar_efficiency))


LEARNED = "ec_curve"  # the model the real section's comparisons and sentences are about


def real_headline_key(plans_of_a_limit: dict, alphas) -> str:
    """The real plan the comparisons lead with: the calibrated headline plan (`headline_plan`) with
    the range guard (the planner's default) where it was planned; uncalibrated where there is no
    calibration."""
    key = "uncalibrated" if alpha_key(min(alphas)) not in plans_of_a_limit else headline_plan(plans_of_a_limit, alphas)
    return key + GUARDED if key + GUARDED in plans_of_a_limit else key


@dataclass(frozen=True)
class RealFacts:
    """What the real section's sentences say of ec_curve at one n_EC, at the headline plan."""

    n_ec: int
    key: str
    rate: verdicts.RateVerdict
    efficiency: verdicts.EfficiencyVerdict
    against_cubic: verdicts.Verdict | None  # ec_curve's per-textile efficiency against the monotone cubic's

    @property
    def meets_bar(self) -> bool:
        """No test puts the plans outside the bar: the rate is consistent with it, and the efficiency
        is not below it."""
        return self.rate.kind == verdicts.CONSISTENT and self.efficiency.kind != "below"


def real_facts(results: dict[str, dict[int, dict]], n_ecs, alphas, bar_rate: float, bar_efficiency: float,
               alpha: float = 0.05) -> list[RealFacts]:
    """The facts at each of `n_ecs`; the comparisons with the cubic are one family, Holm over n_EC."""
    keys, pairs = {}, {}
    for n_ec in n_ecs:
        by_limit = results[LEARNED][n_ec]
        keys[n_ec] = key = real_headline_key(next(iter(by_limit.values())), alphas)
        cubic = results.get(CUBIC, {}).get(n_ec)
        if cubic is not None:
            pairs[n_ec] = (textile_efficiency(all_rows(by_limit, key)), textile_efficiency(all_rows(cubic, key)))
    against = verdicts.compare_family(pairs, alpha, log=False) if pairs else {}
    facts = []
    for n_ec in n_ecs:
        rows = all_rows(results[LEARNED][n_ec], keys[n_ec])
        facts.append(RealFacts(n_ec, keys[n_ec], rate_verdict(rows, bar_rate, alpha), efficiency_bar(rows, bar_efficiency),
                               against.get(n_ec)))
    return facts


def per_run(results_of_model: dict, seed: int) -> dict[str, float]:
    """One training run's share of the plans (its own test pulls, every limit): MLflow metrics
    `pull/<plan>/violation_rate` and `pull/<plan>/efficiency`."""
    metrics = {}
    for key in next(iter(results_of_model.values())):
        rows = [row for plans in results_of_model.values() for row in plans[key]["rows"] if row["seed"] == seed]
        if rows:
            summary = summarise(rows)
            metrics[f"pull/{key}/violation_rate"] = summary["violation_rate"]
            metrics[f"pull/{key}/efficiency"] = summary["median_efficiency"]
    return metrics
