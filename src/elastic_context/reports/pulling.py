"""Force-limited pulling on the forecasts (planning.py): per model, limit and target rate α, the
calibrated margin and how the plans fare on the unseen textiles; tables, paired comparisons.

A *pull* is one model's forecast of one textile with that textile's true force. Calibration pulls
set the margin; test pulls (the unseen test textiles) are judged with it. On the simulated textiles
the calibration is cross-conformal (`cross_calibration`, docs/pulling.md): the runs of one variant
are the folds of a cross-validation over the textiles, so every run's forecasts of textiles it never
trained on (its validation textiles, and its test textiles) are calibration pulls for the *other*
runs' plans, at no extra training. Seed s's margin is calibrated on every such pull except those of
the textiles seed s is tested on, with the score at seed s's own limit, so no test textile's
forecast or force enters its own margin. What does enter: the other runs trained on seed s's test
textiles. That is the dependence of cross-conformal prediction and CV+ (Vovk 2015; Barber et al.
2021), whose guarantee is a violation rate of at most 2α rather than α; the report gives the
measured rate beside the bar.

Every verdict is a test on the distinct test textiles (elastic_context/verdicts.py): a violation
rate exceeds its bar only when the exact binomial test and a bootstrap over textiles both say so;
a median efficiency carries an interval that resamples textiles; one model reaches further than
another when the signed-rank test on per-textile mean efficiencies says so. The plans of one
textile (its seeds, limits and target trials) are never counted as independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from elastic_context import planning, verdicts
from elastic_context.data import real_samples as rs
from elastic_context.data.sim_graphs import split_textiles
from elastic_context.training.sim import load_model, rollout_many

@dataclass(frozen=True)
class Pull:
    seed: int
    textile: str
    actions: np.ndarray   # a_1 … a_T: gripper displacement [m] (simulated) or strain (real)
    forecast: np.ndarray  # force at each action [N]
    truth: np.ndarray
    reach: int | None = None  # leading actions within the model's training range (the range guard); None: no range


GUARDED = "_guarded"  # the suffix of a plan's key with the range guard


def alpha_key(alpha: float) -> str:
    return f"alpha{alpha:g}"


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
    return {"pairs": len(rows), "violations": violations, "violation_rate": violations / len(rows),
            "median_efficiency": float(np.median([row["efficiency"] for row in rows]))}


def evaluate_model(calibration: dict[int, list[Pull]], test: list[Pull], limits: dict[str, dict[int, float]],
                   alphas: list[float], guard: bool = False) -> dict:
    """{limit name: {"uncalibrated" | alpha key | "alpha_min": {margins_n, margin_n, rows, summary…}}} for
    one model; `calibration` holds each seed's calibration pulls (none: uncalibrated plans only).
    `guard` adds each plan with the range guard as `<key>_guarded`.

    Seed s's margin is split conformal over its calibration pulls' scores at seed s's limit
    (`margins_n`, per seed; `margin_n`, their median, is what the tables show). `alpha_min` is the
    smallest rate the calibration pulls certify, 1 / (n + 1) with n the fewest pulls of a seed,
    where that is above the smallest α asked for (n pulls certify no α below it: their margin is
    infinite)."""
    seeds = sorted({pull.seed for pull in test})
    n = min((len(calibration.get(seed, [])) for seed in seeds), default=0) if calibration else 0
    levels = {alpha_key(alpha): alpha for alpha in alphas} if calibration else {}
    if levels and n and 1 / (n + 1) > min(alphas):
        levels["alpha_min"] = 1 / (n + 1)
    out = {}
    for name, by_seed in limits.items():
        scores = {seed: [planning.margin_score(p.forecast, p.truth, by_seed[seed]) for p in calibration.get(seed, [])]
                  for seed in seeds}
        plans = {"uncalibrated": (dict.fromkeys(seeds, 0.0), None)} | {
            key: ({seed: planning.calibrated_margin(scores[seed], alpha) for seed in seeds}, alpha)
            for key, alpha in levels.items()}
        out[name] = {}
        for guarded in (False, True) if guard else (False,):
            for key, (margins, alpha) in plans.items():
                rows = plan_rows(test, by_seed.__getitem__, margins.__getitem__, guarded)
                out[name][key + GUARDED * guarded] = {
                    "alpha": alpha, "guarded": guarded, "margin_n": float(np.median(list(margins.values()))),
                    "margins_n": margins, "calibration_pulls": n, **summarise(rows),
                    "stopped_at_edge": sum(row["edge"] for row in rows), "rows": rows}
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
    return verdicts.violation_rate([(textile_of(row), row["violation"]) for row in rows], target, alpha)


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
                               "textiles": len({textile_of(row) for row in rows})}
    return out


def fmt_margin(margin: float) -> str:
    return "∞" if math.isinf(margin) else f"{margin:.3f}"


def fmt_margins(margins: list[float]) -> str:
    if all(math.isinf(m) for m in margins):
        return "∞ at every limit (never pulls)"
    return " / ".join(map(fmt_margin, margins))


def json_ready(value):
    """`value` with every infinite margin as None (JSON has no infinity): "never pulls"."""
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def sim_pulls(textiles, models_dir, variant: str, seeds, folds: int, val_textiles: int, a_max_m: float
              ) -> tuple[list[Pull], list[Pull]]:
    """(validation, test) pulls of one variant: each seed's saved model rolled out on its validation
    and on its test textiles (the splits training used), forecasts against the simulated force."""
    by_k = {t.k: t for t in textiles}
    steps = textiles[0].actions.shape[0]
    actions = np.arange(1, steps + 1) * a_max_m / steps  # the gripper's displacement after each action
    validation, test = [], []
    for seed in seeds:
        module, _ = load_model(Path(models_dir) / variant / f"{seed}.pt")
        _, val_ks, test_ks = split_textiles(sorted(by_k), seed, folds, val_textiles)
        ks = list(val_ks) + list(test_ks)
        _, forces = rollout_many(module, [by_k[k] for k in ks], variant)
        for k, forecast in zip(ks, forces):
            pull = Pull(seed, f"k{k:g}", actions, forecast, by_k[k].force[1:])
            (validation if k in val_ks else test).append(pull)
    return validation, test


def cross_calibration(validation: list[Pull], test: list[Pull]) -> dict[int, list[Pull]]:
    """Per seed s, its calibration pulls (module docstring): every run's forecasts of textiles it
    never trained on (`validation` and `test` pulls), less those of the textiles seed s is tested on."""
    tested: dict[int, set[str]] = {}
    for pull in test:
        tested.setdefault(pull.seed, set()).add(pull.textile)
    return {seed: [pull for pull in validation + test if pull.textile not in textiles]
            for seed, textiles in sorted(tested.items())}


def sim_limits(textiles, seeds, folds: int, val_textiles: int, percentiles, fixed_n) -> dict[str, dict[int, float]]:
    """Limits per seed: percentiles of the force at the end of the pull over that seed's training
    textiles, and fixed values [N]."""
    by_k = {t.k: t for t in textiles}
    limits = {}
    for q in percentiles:
        limits[f"p{q:g} of training F(a_max)"] = {
            seed: float(np.percentile([by_k[k].force[-1] for k in split_textiles(sorted(by_k), seed, folds, val_textiles)[0]], q))
            for seed in seeds}
    for value in fixed_n:
        limits[f"{value:g} N"] = dict.fromkeys(seeds, float(value))
    return limits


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


def plan_label(key: str, plans_of_a_limit: dict) -> str:
    if key == "uncalibrated":
        return "δ = 0 (uncalibrated)"
    alpha = plans_of_a_limit[key]["alpha"]
    return f"α = {100 * alpha:.3g} %" + (" (the smallest certifiable)" if key == "alpha_min" else "")


def pct(value: float) -> str:
    return f"{100 * value:.0f} %"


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


def bar_words(rate: verdicts.RateVerdict, efficiency: verdicts.EfficiencyVerdict) -> str:
    """The plan against its bar, as the two tests say it, with their evidence."""
    return (f"its violation rate {rate.claim()} {rate.evidence()}, and its efficiency {efficiency.claim()} "
            f"{efficiency.evidence()}")


def reach_words(verdict: verdicts.Verdict, a: str, b: str) -> str:
    if verdict.kind == verdicts.BETTER:
        return f"{a}'s plans reach further than {b}'s {verdict.evidence()}"
    if verdict.kind == verdicts.WORSE:
        return f"{b}'s plans reach further than {a}'s {verdict.evidence()}"
    if verdict.n == 0 or verdict.p is None:
        return f"{a}'s and {b}'s plans reach equally far on every textile"
    return f"whether {a}'s plans reach further than {b}'s is undecided {verdict.evidence()}: {verdict.why_undecided()}"


def sim_markdown(results: dict[str, dict], alphas, bar_rate: float, bar_efficiency: float,
                 compare: tuple[str, str] = ("ec1", "baseline"),
                 calibrated_on: str = "its validation textiles pooled over the seeds", alpha: float = 0.05) -> list[str]:
    """The simulated-textile section: every model and plan, the two compared per limit, their paired
    comparison, and sentences chosen by the numbers; `calibrated_on` says where the calibration
    pulls come from."""
    first_model = next(iter(results.values()))
    limits = list(first_model)
    plans = list(first_model[limits[0]])
    n = first_model[limits[0]]["uncalibrated"]["calibration_pulls"]
    pairs = first_model[limits[0]]["uncalibrated"]["pairs"]
    lines = ["### Simulated textiles", "",
             f"Each variant's margin δ is calibrated per seed on {calibrated_on} (at least {n} pulls a seed), "
             f"per limit (the tables show the median δ over the seeds), and its plans are judged on the {pairs} (seed, unseen test textile) pairs at each of these "
             f"limits: {', '.join(limits)}. Efficiency a*/a_opt is 0 for a plan that violates.", "",
             "| variant | plan | median δ per limit [N] | violations | violation rate | median efficiency |",
             "|---|---|---|---:|---:|---:|"]
    summary = declared(results)
    for model, by_limit in results.items():
        for key in plans:
            margins = fmt_margins([by_limit[name][key]["margin_n"] for name in limits])
            violations = sum(by_limit[name][key]["violations"] for name in limits)
            lines.append(f"| {model} | {plan_label(key, by_limit[limits[0]])} | {margins} | {violations} / "
                         f"{pairs * len(limits)} | {pct(summary[model][key]['violation_rate'])} | "
                         f"{pct(summary[model][key]['efficiency'])} |")
    a, b = compare
    if a not in results or b not in results:
        return lines
    facts = headline(results, a, b, alphas, bar_rate, bar_efficiency, alpha)
    key = facts.key
    label = plan_label(key, results[a][limits[0]])
    lines += ["", f"{a} against {b} at {label}, per limit (each textile's efficiency paired across the two; exact "
              "signed-rank, two-sided, zero differences dropped):", "",
              f"| limit | median δ {a} / {b} [N] | violations {a} / {b} | median efficiency {a} / {b} | textiles {a} more / less efficient | p |",
              "|---|---|---|---|---|---:|"]
    for name in limits:
        pa, pb = results[a][name][key], results[b][name][key]
        test = efficiency_verdict(pa["rows"], pb["rows"], alpha)
        losses = test.n - test.detail.get("wins", 0) - (test.n - test.detail.get("nonzero", 0))
        lines.append(f"| {name} | {fmt_margin(pa['margin_n'])} / {fmt_margin(pb['margin_n'])} | {pa['violations']} / "
                     f"{pb['violations']} | {pct(pa['median_efficiency'])} / {pct(pb['median_efficiency'])} | "
                     f"{test.detail.get('wins', 0)} / {losses} | {verdicts.format_p(test.p, 3)} |")
    lines += ["", *conclusions(results, a, b, facts, alphas, n)]
    return lines


def conclusions(results, a, b, facts: Headline, alphas, n) -> list[str]:
    limits, key = list(results[a]), facts.key
    target = min(alphas)
    rank = math.ceil((n + 1) * (1 - target))
    out = []
    if rank > n:
        out.append(f"- **α = {100 * target:g} % cannot be certified** by {n} calibration pulls: its margin is the "
                   f"score of rank {rank} among {n}, which does not exist, so that plan never pulls. The smallest "
                   f"rate {n} pulls certify is 1/{n + 1} = {100 / (n + 1):.2g} % (the largest score); the sentences "
                   "below are at that rate.")
    summary = declared(results)
    out.append(f"- {a}'s calibrated plan: {bar_words(facts.rate, facts.efficiency)}.")
    out.append(f"- {b}'s margin is wider than {a}'s at {facts.wider} of {len(limits)} limits; it violates "
               f"{summary[b][key]['violations']} of {summary[b][key]['plans']} plans at a median efficiency of "
               f"{pct(summary[b][key]['efficiency'])}.")
    out.append(f"- Averaged over the limits, {reach_words(facts.reach, a, b)}.")
    failures = [f"{row['textile']} (seed {row['seed']}, {name})" for name in limits
                for row in results[a][name][key]["rows"] if row["violation"]]
    out.append(f"- Where {a}'s plan fails: " + ("nowhere." if not failures else "; ".join(failures) + "."))
    return out


LEARNED = "ec_curve"  # the model the real section's comparisons and sentences are about


def real_headline_key(plans_of_a_limit: dict, alphas) -> str:
    """The real plan the comparisons lead with: the calibrated headline plan (`headline_plan`) with
    the range guard (the planner's default) where it was planned; uncalibrated where there is no
    calibration."""
    key = "uncalibrated" if alpha_key(min(alphas)) not in plans_of_a_limit else headline_plan(plans_of_a_limit, alphas)
    return key + GUARDED if key + GUARDED in plans_of_a_limit else key


def real_plan_label(key: str, plans_of_a_limit: dict) -> str:
    guarded = key.endswith(GUARDED)
    return plan_label(key.removesuffix(GUARDED), plans_of_a_limit) + (", range guard" if guarded else "")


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


def real_markdown(results: dict[str, dict[int, dict]], n_ecs_shown, alphas, bar_rate: float, bar_efficiency: float,
                  calibrated_on: str, alpha: float = 0.05) -> list[str]:
    """The real-textile section: every model's plans at the n_EC values shown (uncalibrated and
    calibrated, without and with the range guard), ec_curve paired against the others, and
    sentences chosen by the numbers; `calibrated_on` says where the calibration pulls come from."""
    lines = ["### Real textiles", ""]
    any_model = results.get(LEARNED) or next(iter(results.values()))
    n_ecs = [n for n in n_ecs_shown if n in any_model]
    if not n_ecs:
        return lines + ["No run with n_EC in " + ", ".join(map(str, n_ecs_shown)) + "."]
    first = any_model[n_ecs[0]]
    limits = list(first)
    pulls = first[limits[0]]["uncalibrated"]["pairs"]
    lines += [f"Plans on {pulls} pulls (unseen test textiles × their target trials, over the seeds) at the limits "
              f"{', '.join(limits)}; the actions are the trial's strains. Each seed's margin is split conformal per "
              f"limit over {calibrated_on}; no test textile enters any margin, and the seeds are not pooled "
              "(docs/pulling.md). With the *range guard* a plan stops at the largest u = ε/ε(σ_max) its model "
              "trained on (the monotone cubic has no training range, so the guard leaves it unchanged).", "",
              "| n_EC | model | plan | median δ per limit [N] | violations | violation rate | median efficiency | "
              "stopped at the range edge |", "|---:|---|---|---|---:|---:|---:|---:|"]
    for n_ec in n_ecs:
        for model, by_nec in results.items():
            if n_ec not in by_nec:
                continue
            summary = declared({model: by_nec[n_ec]})[model]
            for key in by_nec[n_ec][limits[0]]:
                plans = [by_nec[n_ec][name][key] for name in limits]
                lines.append(f"| {n_ec} | {model} | {real_plan_label(key, by_nec[n_ec][limits[0]])} | "
                             f"{fmt_margins([p['margin_n'] for p in plans])} | {sum(p['violations'] for p in plans)} / "
                             f"{sum(p['pairs'] for p in plans)} | {pct(summary[key]['violation_rate'])} | "
                             f"{pct(summary[key]['efficiency'])} | {sum(p['stopped_at_edge'] for p in plans)} |")
    if LEARNED not in results:
        return lines
    key = real_headline_key(results[LEARNED][n_ecs[0]][limits[0]], alphas)
    lines += ["", f"{LEARNED} against the others at {real_plan_label(key, results[LEARNED][n_ecs[0]][limits[0]])}: each "
              "test textile's efficiency averaged over its plans (seeds, limits, target trials: they share its context "
              "trial), paired across the two (exact signed-rank, two-sided, zero differences dropped):", "",
              f"| n_EC | other | textiles | {LEARNED} more / less efficient | mean difference | p |",
              "|---:|---|---:|---|---:|---:|"]
    for n_ec in n_ecs:
        for other, by_nec in results.items():
            if other == LEARNED or n_ec not in by_nec or key not in by_nec[n_ec][limits[0]]:
                continue
            test = efficiency_verdict(all_rows(results[LEARNED][n_ec], key), all_rows(by_nec[n_ec], key), alpha)
            losses = test.detail.get("nonzero", 0) - test.detail.get("wins", 0)
            lines.append(f"| {n_ec} | {other} | {test.n} | {test.detail.get('wins', 0)} / {losses} | "
                         f"{100 * (test.effect or 0):+.0f} points | {verdicts.format_p(test.p, 3)} |")
    lines.append("")
    for facts in real_facts(results, n_ecs, alphas, bar_rate, bar_efficiency, alpha):
        line = f"- n_EC = {facts.n_ec}: {LEARNED}'s plan: {bar_words(facts.rate, facts.efficiency)}"
        if facts.against_cubic is not None:
            line += f"; against the monotone cubic, {reach_words(facts.against_cubic, LEARNED, 'the cubic')}"
        lines.append(line + ".")
    return lines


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


README_LEAD = "**Force-limited pulling**"


def readme_paragraph(sim: dict[str, dict], real: dict[str, dict[int, dict]], alphas, bar_rate: float,
                     bar_efficiency: float, n_ecs_shown, real_bar_rate: float, real_bar_efficiency: float,
                     compare: tuple[str, str] = ("ec1", "baseline"), alpha: float = 0.05) -> str:
    """The README's summary of the pull stage, each clause chosen by a test of `reports/pull.md` (the
    stage writes both), with the test and its textiles named; the p-values are in the report."""
    a, b = compare
    limits = list(sim[a])
    facts = headline(sim, a, b, alphas, bar_rate, bar_efficiency, alpha)
    target = ("its target violation rate" if facts.key != "alpha_min"
              else "the smallest violation rate its calibration pulls certify")
    rate = facts.rate
    verdict = (f"violate more often than {pct(bar_rate)}" if rate.kind == verdicts.EXCEEDS
               else f"violate at a rate consistent with {pct(bar_rate)}"
               + (" at the textile level, though not plan by plan" if rate.p_binomial <= alpha else ""))
    verdict += {"meets": ", at an efficiency that reaches its bar", "below": ", at an efficiency below its bar",
                verdicts.UNDECIDED: ", at an efficiency undecided against its bar"}[facts.efficiency.kind]
    wider = facts.wider
    margin = ("at every limit" if wider == len(limits) else "at no limit" if wider == 0
              else "at most limits" if 2 * wider > len(limits) else "at some limits")
    reach = {verdicts.BETTER: f"{a}'s plans reach further", verdicts.WORSE: f"{b}'s plans reach further"}.get(
        facts.reach.kind, f"whether {a}'s plans reach further is undecided")
    sentences = [f"{README_LEAD} (beyond the paper, `docs/pulling.md`): how far may a robot pull "
                 f"an unseen textile before the force exceeds a limit? On the simulated textiles, with a safety margin "
                 f"calibrated for {target} on the other runs' forecasts of textiles they never trained on, {a}'s plans "
                 f"{verdict} ({rate.violations} of {rate.plans} plans on {rate.textiles} textiles, exact binomial p = "
                 f"{verdicts.format_p(rate.p_binomial)}, textile bootstrap; median efficiency "
                 f"{pct(facts.efficiency.median)}, interval {pct(facts.efficiency.interval[0])}–"
                 f"{pct(facts.efficiency.interval[1])}); {b}'s calibrated margin is wider {margin}, and {reach} "
                 f"(signed-rank test on {facts.reach.n} textiles, p = {verdicts.format_p(facts.reach.p)})."]
    shown = [n for n in n_ecs_shown if LEARNED in real and n in real[LEARNED]]
    if shown:
        facts = real_facts(real, shown, alphas, real_bar_rate, real_bar_efficiency, alpha)
        calibrated = not facts[0].key.startswith("uncalibrated")
        held = [f.n_ec for f in facts if f.meets_bar]
        where = (f"no textile-level test puts {LEARNED}'s plans outside their bar at any n_EC shown"
                 if len(held) == len(shown) else f"tests put {LEARNED}'s plans outside their bar at every n_EC shown"
                 if not held else f"{LEARNED}'s plans stay within their bar at n_EC = " + ", ".join(map(str, held))
                 + " only")
        further = [f.n_ec for f in facts if f.against_cubic is not None and f.against_cubic.kind == verdicts.BETTER]
        reach = ("reach further than the monotone cubic's at every n_EC shown" if len(further) == len(shown)
                 else "are undecided or behind against the monotone cubic's at every n_EC shown" if not further
                 else "reach further than the monotone cubic's at n_EC = " + ", ".join(map(str, further)))
        margin = ("with margins calibrated on an inner cross-validation over each run's training textiles and the range "
                  "guard" if calibrated else "planned without a margin")
        textiles = facts[0].rate.textiles
        rates = ", ".join(f"n_EC = {f.n_ec}: {f.rate.violations} of {f.rate.plans}, p = {verdicts.format_p(f.rate.p_binomial)}"
                          for f in facts)
        ps = ", ".join(f"{f.n_ec}: p = {verdicts.format_p(f.against_cubic.p)}" for f in facts if f.against_cubic is not None)
        sentences.append(f"On real textiles, {margin}, {where} (violations {rates}), and "
                         f"they {reach} (signed-rank tests on {textiles} textiles, Holm over n_EC"
                         + (f"; {ps}" if ps else "") + ").")
    return " ".join(sentences)
