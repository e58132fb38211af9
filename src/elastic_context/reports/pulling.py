"""The words of force-limited pulling (the pull stage's reports/pull.md and its brief):
tables of every model's plans and the sentences their verdicts choose. The pulls, margins, plans
and verdicts themselves are evaluation/pulling.py's.
"""

from __future__ import annotations

import math

import numpy as np

from elastic_context import planning
from elastic_context.stats import verdicts
from elastic_context.reports import words
from elastic_context.evaluation.pulling import (GUARDED, LEARNED, TEXTILE_MIN, Headline, TextileFacts, all_rows, declared,
                                                efficiency_verdict, is_textile_plan, textile_facts, textile_units,
                                                headline, real_facts, real_headline_key)


def fmt_margin(margin: float) -> str:
    return "∞" if math.isinf(margin) else f"{margin:.3f}"


def fmt_margins(margins: list[float]) -> str:
    if all(math.isinf(m) for m in margins):
        return "∞ at every limit (never pulls)"
    return " / ".join(map(fmt_margin, margins))


def plan_label(key: str, plans_of_a_limit: dict) -> str:
    if key == "uncalibrated":
        return "δ = 0 (uncalibrated)"
    plan = plans_of_a_limit[key]
    if is_textile_plan(key):
        smallest = key.removesuffix(GUARDED) == TEXTILE_MIN
        return (f"α = {100 * plan['alpha']:.3g} % of textiles"
                + (f" (the smallest {plan['calibration_textiles']} textiles promise)" if smallest else ""))
    return f"α = {100 * plan['alpha']:.3g} %" + (" (the smallest certifiable)" if key == "alpha_min" else "")


def guarantee(key: str) -> str:
    """Which unit a plan's promise is about: "of textiles" or "of plans" (none for an uncalibrated plan)."""
    return "of textiles" if is_textile_plan(key) else "" if key.startswith("uncalibrated") else "of plans"


def pct(value: float) -> str:
    return f"{100 * value:.0f} %"


def bar_words(rate: verdicts.RateVerdict, efficiency: verdicts.EfficiencyVerdict) -> str:
    """The plan against its bar, as the two tests say it, with their evidence."""
    return (f"its violation rate {words.rate_clause(rate)} {rate.evidence()}, and its efficiency {words.efficiency_phrase(efficiency)} "
            f"{efficiency.evidence()}")


def reach_words(verdict: verdicts.Verdict, a: str, b: str) -> str:
    if verdict.too_few:
        return f"whether {a}'s plans reach further than {b}'s is undecided: {verdict.why_undecided()}"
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
             "| variant | plan | median δ per limit [N] | violations | violation rate | violated textiles (seed × limit) | "
             "median efficiency |",
             "|---|---|---|---:|---:|---:|---:|"]
    summary = declared(results)
    for model, by_limit in results.items():
        for key in plans:
            margins = fmt_margins([by_limit[name][key]["margin_n"] for name in limits])
            violations = sum(by_limit[name][key]["violations"] for name in limits)
            lines.append(f"| {model} | {plan_label(key, by_limit[limits[0]])} | {margins} | {violations} / "
                         f"{pairs * len(limits)} | {pct(summary[model][key]['violation_rate'])} | "
                         f"{summary[model][key]['violated_textiles']} / {summary[model][key]['textile_units']} | "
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


def real_plan_label(key: str, plans_of_a_limit: dict) -> str:
    guarded = key.endswith(GUARDED)
    return plan_label(key.removesuffix(GUARDED), plans_of_a_limit) + (", range guard" if guarded else "")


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
              "| n_EC | model | plan | median δ per limit [N] | violations | violation rate | violated textiles (seed × "
              "limit) | median efficiency | stopped at the range edge |", "|---:|---|---|---|---:|---:|---:|---:|---:|"]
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
                             f"{summary[key]['violated_textiles']} / {summary[key]['textile_units']} | "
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


def brief(sim: dict[str, dict], real: dict[str, dict[int, dict]], alphas, bar_rate: float, bar_efficiency: float,
          n_ecs_shown, real_bar_rate: float, real_bar_efficiency: float,
          compare: tuple[str, str] = ("ec1", "baseline"), alpha: float = 0.05) -> list[str]:
    """The section's answer in short sentences, one claim each, every word chosen by a verdict of
    the tables below (the tests: docs/statistics.md)."""
    a, b = compare
    limits = list(sim[a])
    facts = headline(sim, a, b, alphas, bar_rate, bar_efficiency, alpha)
    rate, efficiency = facts.rate, facts.efficiency
    wider = facts.wider
    margin = ("at every limit" if wider == len(limits) else "at no limit" if wider == 0
              else "at most limits" if 2 * wider > len(limits) else "at some limits")
    lines = [f"- On unseen simulated textiles, {a}'s calibrated plans let the force exceed its limit in "
             f"{pct(rate.violations / rate.plans)} of plans: that rate {words.rate_clause(rate)}, the target.",
             f"- Their median efficiency is {pct(efficiency.median)}: it {words.efficiency_phrase(efficiency)}.",
             f"- {b}'s calibrated margin is wider {margin}, and {reach_words(facts.reach, a, b)}."]
    if facts.key == "alpha_min":
        lines.insert(0, f"- The calibration pulls cannot certify {pct(min(alphas))}: the plans below are calibrated for "
                        "the smallest violation rate they certify.")
    shown = [n for n in n_ecs_shown if LEARNED in real and n in real[LEARNED]]
    for facts in real_facts(real, shown, alphas, real_bar_rate, real_bar_efficiency, alpha) if shown else []:
        lines += [f"- On unseen real textiles at n_EC = {facts.n_ec}, {LEARNED}'s plans exceed the limit in "
                  f"{pct(facts.rate.violations / facts.rate.plans)} of plans: that rate {words.rate_clause(facts.rate)}.",
                  f"- Their median efficiency there is {pct(facts.efficiency.median)}: it {words.efficiency_phrase(facts.efficiency)}."]
    by_textile = [(f"On unseen simulated textiles, {a}'s plans", textile_facts(sim[a], alphas, bar_efficiency, alpha))]
    by_textile += [(f"On unseen real textiles at n_EC = {n}, {LEARNED}'s plans",
                    textile_facts(real[LEARNED][n], alphas, real_bar_efficiency, alpha, guarded=True)) for n in shown]
    lines += [f"- {textile_sentence(where, facts)}" for where, facts in by_textile if facts is not None]
    return lines


def textile_sentence(where: str, facts: TextileFacts) -> str:
    """The textile-level plan in one sentence: its promise, the violated textiles against it, its efficiency."""
    rate = facts.rate
    return (f"{where}, with the margin calibrated by textile (a promise about the next textile: at most "
            f"{100 * facts.level:.3g} %, the smallest level {facts.calibration_textiles} calibration textiles promise"
            + (")" if facts.key.removesuffix(GUARDED) == TEXTILE_MIN else " they promise it)")
            + f", {rate.violations} of {rate.plans} test textiles (seed × limit) are violated: that share "
            f"{words.rate_clause(rate)}; their median efficiency is {pct(facts.efficiency.median)}: it "
            f"{words.efficiency_phrase(facts.efficiency)}.")


def guarantees_markdown(rows_of: list[tuple[str, dict, str]], alphas, bar_of, alpha: float = 0.05) -> list[str]:
    """The two guarantees on the same plans, per model: the pull-level margin at the smallest α (today's,
    a promise of plans) and the textile-level one (a promise of textiles), each counted both ways,
    with the efficiency the textile guarantee costs (each textile's mean efficiency paired across the
    two; exact signed-rank, two-sided). `rows_of`: (label, {limit: plans}, plan-key suffix)."""
    lines = ["### Two guarantees on the same plans: of plans, of textiles", "",
             "A robot meets a new textile. The pull-level margin ranks calibration pulls as if a textile's pulls were "
             "independent: its promise is about plans. The textile-level margin takes one score a calibration textile "
             "(the largest its pulls need, over the pulls a test textile gets: its first trial as context) and ranks "
             "the textiles: its promise is that a new textile's plans at a limit all stay under it (docs/pulling.md). "
             "Both are counted both ways: violated plans, and violated test textiles (a textile at a seed and limit "
             "with any plan over it).", "",
             "| model | plan | guarantee | violated textiles (seed × limit) | violated plans | median efficiency | "
             "textiles more / less efficient (textile vs pull) | p |", "|---|---|---|---:|---:|---:|---|---:|"]
    for label, by_limit, suffix in rows_of:
        first = next(iter(by_limit.values()))
        facts = textile_facts(by_limit, alphas, bar_of(label), alpha, guarded=bool(suffix))
        pull_key = pull_plan_key(first, alphas, suffix)
        if facts is None or pull_key is None:
            continue
        for key in (pull_key, facts.key):
            rows = all_rows(by_limit, key)
            units = [violated for _t, violated in textile_units(rows)]
            cells = [f"{sum(units)} / {len(units)}", f"{sum(r['violation'] for r in rows)} / {len(rows)}",
                     pct(float(np.median([r['efficiency'] for r in rows])))]
            if key == facts.key:
                cost = efficiency_verdict(rows, all_rows(by_limit, pull_key), alpha)
                losses = cost.detail.get("nonzero", 0) - cost.detail.get("wins", 0)
                cells += [f"{cost.detail.get('wins', 0)} / {losses}", verdicts.format_p(cost.p, 3)]
            else:
                cells += ["", ""]
            lines.append(f"| {label} | {real_plan_label(key, first)} | {guarantee(key)} | " + " | ".join(cells) + " |")
    return lines


def pull_plan_key(plans_of_a_limit: dict, alphas, suffix: str) -> str | None:
    key = f"alpha{min(alphas):g}{suffix}"
    return key if key in plans_of_a_limit else None


def promise_table(settings: list[tuple[str, int, str, str]], alpha: float) -> list[str]:
    """What a count of calibration textiles can promise: (setting, textiles a seed calibrates on, a note
    to the level, the median efficiency of its textile-level plans or why there is none)."""
    lines = ["### What a textile count can promise", "",
             f"A split-conformal bound at level α over m calibration textiles needs ⌈(m + 1)(1 − α)⌉ ≤ m, so m textiles "
             f"promise no level below 1/(m + 1), and {100 * alpha:g} % needs {planning.textiles_needed(alpha)} textiles "
             "(planning.textiles_needed). The plans above run at the smallest level their textiles promise where "
             f"{100 * alpha:g} % is out of reach; no seed's textiles are pooled with another's.", "",
             f"| setting | calibration textiles a seed | the smallest level promised | textiles {100 * alpha:g} % needs | "
             "median efficiency there |", "|---|---:|---:|---:|---|"]
    for setting, m, note, efficiency in settings:
        lines.append(f"| {setting} | {m} | {100 * planning.smallest_level(m):.3g} %{note} | "
                     f"{planning.textiles_needed(alpha)} | {efficiency} |")
    return lines
