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
