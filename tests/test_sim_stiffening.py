"""studies/sim_stiffening and sim_stiffening_stable, hand-computed: the zigzag's amplitude for a crimp
(sim/mesh.py's), the RMS of a simulated curve against a real one as a share of the real peak, and
both verdicts' rules."""

import math

import numpy as np
import pytest

from elastic_context.sim import mesh
from studies.sim_stiffening import work
from studies.sim_stiffening.__main__ import verdict
from studies.sim_stiffening_stable.__main__ import verdict as stable_verdict


def test_a_spring_between_rows_at_plus_and_minus_a_is_one_plus_the_crimp_times_the_row_spacing():
    spacing = 0.0075
    for crimp in (0.0, 0.25, 1.0):
        amplitude = mesh.zigzag_amplitude(crimp, spacing)
        assert math.hypot(spacing, 2 * amplitude) == pytest.approx(spacing * (1 + crimp))
    assert mesh.zigzag_amplitude(0.0, spacing) == 0.0


def test_the_score_is_the_rms_gap_over_the_real_range_as_a_share_of_the_real_peak():
    strain = np.linspace(0.0, 1.0, 11)
    real = 1000.0 * strain
    assert work.rms_of_peak(strain, real, strain, real) == pytest.approx(0.0)
    assert work.rms_of_peak(strain, real + 100.0, strain, real) == pytest.approx(0.1)  # 100 Pa off a 1000 Pa peak
    # a simulated curve that stops at half the range continues along its end tangent: the same line
    assert work.rms_of_peak(strain[:6], real[:6], strain, real) == pytest.approx(0.0, abs=1e-12)


def fit(name, rms, stable, wall):
    return {"name": name, "best": {"rms_of_peak": rms}, "episode": {"stable": stable, "wall_s": wall}}


def test_go_needs_three_quarters_followed_every_episode_stable_and_at_most_twice_the_cost():
    references = [{"wall_s": 10.0}, {"wall_s": 30.0}]  # today's: 20 s
    good = [fit(str(i), 0.10, True, 30.0) for i in range(4)]
    assert verdict(good, references, 4)["word"] == "go"
    assert verdict(good, references, 4)["cost_ratio"] == pytest.approx(1.5)
    one_off = [fit("0", 0.20, True, 30.0)] + good[1:]
    assert verdict(one_off, references, 4)["word"] == "go"  # 3 of 4 followed: the 12-of-16 share
    two_off = [fit("0", 0.20, True, 30.0), fit("1", 0.16, True, 30.0)] + good[2:]
    assert verdict(two_off, references, 4)["word"] == "no-go"
    unstable = [fit("0", 0.10, False, 30.0)] + good[1:]
    assert verdict(unstable, references, 4)["word"] == "no-go"
    costly = [fit(str(i), 0.10, True, 41.0) for i in range(4)]
    assert verdict(costly, references, 4)["word"] == "no-go"


def episode(name, stable, wall, crimp=0.4, strain=0.6):
    return {"name": name, "stable": stable, "wall_s": wall, "crimp": crimp, "task_strain": strain}


def test_stable_go_needs_every_episode_finished_at_most_twice_the_cost_and_reports_the_reach():
    flat = [episode("20", True, 10.0, 0.0), episode("115", True, 30.0, 0.0)]  # the flat cloth's: 20 s
    fits = [episode("a", True, 30.0), episode("b", True, 50.0, crimp=1.5, strain=1.2)]
    outcome = stable_verdict(fits, flat)
    assert outcome["word"] == "go" and outcome["cost_ratio"] == pytest.approx(2.0)  # 40 s: at the bar
    assert outcome["reached"] == ["a"]  # b's task stays below its crimp: reported, not a condition
    assert stable_verdict([episode("a", True, 30.0), episode("b", True, 51.0)], flat)["word"] == "no-go"  # 2.025×
    assert stable_verdict([episode("a", True, 30.0), {**episode("b", False, 5.0), "reason": "x"}], flat)["word"] == "no-go"
    assert stable_verdict(fits, [*flat, {**episode("70", False, 1.0, 0.0), "reason": "x"}])["word"] == "no-go"


def table1_records(stiff_factor: float, linear_factor: float) -> dict:
    """Hand-made records over 20 textiles: ec2 and ec5 at `factor` × ec1's error on each dataset."""
    ks = [f"{20 + 5 * i:g}" for i in range(20)]
    rng = np.random.default_rng(0)

    def runs(factor):
        ec1 = {k: float(m) for k, m in zip(ks, rng.uniform(0.05, 0.2, size=20))}
        scale = {k: float(f) for k, f in zip(ks, rng.uniform(0.9, 1.1, size=20))}  # each textile its own effect
        by_variant = {"ec1": ec1, "baseline": {k: 8 * v for k, v in ec1.items()}, "oracle": dict(ec1)}
        for variant in ("ec2", "ec5"):
            by_variant[variant] = {k: v * factor * scale[k] for k, v in ec1.items()}
        return {v: {"0": by_k} for v, by_k in by_variant.items()}

    facts = {k: {"crimp": 0.5, "damping": 0.3, "task_strain": 1.0, "ec5_pa": [1.0, 1.2, 1.4, 1.6, 1.8]} for k in ks}
    return {"stiffening": {"runs": runs(stiff_factor), "textiles": facts},
            "linear": {"runs": runs(linear_factor), "textiles": facts}}


def test_table1_across_n_ec_reads_each_dataset_and_tests_the_contrast_as_one():
    from studies.sim_stiffening_table1.__main__ import ec_shape, families, verdicts as table1_verdicts

    records = table1_records(0.5, 1.0)  # a longer context halves the error where textiles stiffen
    shown = families(records)
    assert {v.kind for v in shown["stiffening/longer_vs_ec1"]["verdicts"].values()} == {"better"}
    assert shown["stiffening/longer_vs_ec1"]["verdicts"][2].effect == pytest.approx(0.5, rel=0.05)
    assert shown["stiffening/longer_vs_ec1"]["intervals"][2][0] == pytest.approx(0.5, rel=0.05)
    assert {v.kind for v in shown["linear/longer_vs_ec1"]["verdicts"].values()} == {"equivalent"}
    assert table1_verdicts(records)["stiffening"]["ec1_vs_baseline"].kind == "better"
    contrast = shown["contrast"]["verdicts"]  # the difference of effects, shown: crimped's ratio half of linear's
    assert {v.kind for v in contrast.values()} == {"better"}
    assert contrast[5].effect == pytest.approx(0.5, rel=0.05)
    alike = families(table1_records(1.0, 1.0))["contrast"]["verdicts"]
    assert {v.kind for v in alike.values()} != {"better"}
    assert ec_shape(table1_records(1.0, 1.0), "linear") == {"textiles": 20, "rising": 20, "median_last_over_first": 1.8,
                                                            "min_last_over_first": 1.8, "max_last_over_first": 1.8,
                                                            "task_past_the_crimp": 20}  # 1.0 past a crimp of 0.5


def test_sim_to_real_goal_needs_equivalence_to_real_at_2_to_5_and_a_win_over_linear_at_1_to_5():
    from studies.sim_stiffening_to_real.__main__ import families, goal

    knits = [f"knit {i}" for i in range(16)]
    rng = np.random.default_rng(1)
    real = {str(n): {t: float(v) for t, v in zip(knits, rng.uniform(2, 6, size=16))} for n in range(6)}
    jitter = {t: float(j) for t, j in zip(knits, rng.uniform(0.97, 1.03, size=16))}

    def trained(factor):
        return {model: {n: {t: v * factor * jitter[t] for t, v in by_t.items()} for n, by_t in real.items()}
                for model in ("mlp", "ec_curve")}

    real_trained = {model: real for model in ("mlp", "ec_curve")}
    records = {"stiffening": {"sim_trained": trained(1.0), "real_trained": real_trained},
               "linear": {"sim_trained": trained(8.0), "real_trained": real_trained}}
    assert goal(families(records)) == {"equivalent_to_real_at_2_5": True, "better_than_linear_at_1_5": True}
    records["stiffening"]["sim_trained"] = trained(3.0)  # closer than linear, but not the real-trained's
    assert goal(families(records)) == {"equivalent_to_real_at_2_5": False, "better_than_linear_at_1_5": True}
