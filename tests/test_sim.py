"""Simulated textiles: mesh bookkeeping exactly, physics on a tiny scene, storage round trip."""

import dataclasses

import numpy as np
import pytest

from elastic_context.config import SimulateConfig
from elastic_context.errors import SimulationError
from elastic_context.sim import mesh, storage
from elastic_context.sim.dataset import SimulationRun, config_hash, episode_config, simulate_all, summarize, timings
from elastic_context.sim.episode import context_stretch, simulate_textile
from elastic_context.sim.records import TextileSpec


def test_downsampling_weights_are_a_partition_of_unity_and_keep_corners():
    weights = mesh.downsample_weights(25, 12)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    fine = mesh.grid_vertices(25, 0.18)
    coarse = weights @ fine
    np.testing.assert_allclose(coarse, mesh.grid_vertices(12, 0.18), atol=1e-12)  # bilinear is exact on a plane
    assert np.flatnonzero(weights[0]).tolist() == [0] and np.flatnonzero(weights[-1]).tolist() == [624]


def test_grid_edges_and_grasped_nodes():
    edges = mesh.grid_edges(3)
    assert edges.shape == (2, 24)  # 12 undirected edges of a 3×3 grid, both directions
    pairs = set(map(tuple, edges.T))
    assert (0, 1) in pairs and (1, 0) in pairs and (0, 3) in pairs and (0, 4) not in pairs
    low, high = mesh.grasped_nodes(25, 5)
    assert low.tolist() == [10, 11, 12, 13, 14] and high.tolist() == [610, 611, 612, 613, 614]
    graph_low, graph_high = mesh.coarse_grasped_nodes(25, 12, 5)
    assert graph_low.tolist() == [5, 6] and graph_high.tolist() == [137, 138]


def test_a_crimped_mesh_is_a_zigzag_whose_springs_are_one_plus_crimp_times_the_row_spacing():
    flat, crimped = mesh.grid_vertices(3, 0.2), mesh.grid_vertices(3, 0.2, crimp=0.25)
    np.testing.assert_allclose(crimped[:, :2], flat[:, :2])  # the same (u, v) layout
    amplitude = 0.5 * 0.1 * np.sqrt(1.25 ** 2 - 1.0)  # rows 0.1 m apart: 0.0375 m
    np.testing.assert_allclose(crimped[:, 2], [amplitude] * 3 + [-amplitude] * 3 + [amplitude] * 3)
    np.testing.assert_allclose(np.linalg.norm(crimped[3] - crimped[0]), 0.125)  # h·(1 + c)
    np.testing.assert_allclose(np.linalg.norm(crimped[1] - crimped[0]), 0.1)  # along u: as the flat cloth
    assert mesh.grid_vertices(3, 0.2, crimp=0.0).tolist() == flat.tolist()


def test_a_flat_mesh_file_is_as_before_crimps_existed(tmp_path):
    text = mesh.write_obj(tmp_path / "flat.obj", 2, 1.0).read_text()
    assert text.splitlines()[:2] == ["v -0.5000000 -0.5000000 0.0000000", "v 0.5000000 -0.5000000 0.0000000"]


def test_stretch_strain_counts_the_unfolding_not_the_zigzag():
    crimped = mesh.grid_vertices(5, 0.4, crimp=0.5)
    assert mesh.stretch_strain(crimped, 5, 0.4) == pytest.approx(0.0, abs=1e-12)  # at rest
    straight = mesh.grid_vertices(5, 0.4)
    straight[:, 1] *= 1.5  # every row pulled apart along v by the crimp: the zigzag is straight
    assert mesh.stretch_strain(straight, 5, 0.4) == pytest.approx(0.5)
    one_column = mesh.grid_vertices(5, 0.4)
    one_column[one_column[:, 0] == 0.2, 1] *= 1.2  # the largest column's strain counts
    assert mesh.stretch_strain(one_column, 5, 0.4) == pytest.approx(0.2)


DEFAULT = episode_config(SimulateConfig())
TINY = dataclasses.replace(
    DEFAULT, scene=dataclasses.replace(DEFAULT.scene, n_vertices=9, grasp_count=3), n_coarse=4, n_actions=6,
    task_settle_s=0.1, smooth_window=11, task_dt=1 / 480, sigma_max_pa=3000.0,
)


@pytest.fixture(scope="module")
def tiny_episodes():
    return {k: simulate_textile(k, TINY) for k in (20.0, 60.0, 119.0)}


def test_tiny_scene_physics(tiny_episodes):
    soft, medium, stiff = (tiny_episodes[k] for k in (20.0, 60.0, 119.0))
    for episode in (soft, medium, stiff):
        stress = episode.stretch_stress
        # force grows with stretch: the second half of the stretch carries more stress than the first
        assert stress[-len(stress) // 4:].mean() > stress[: len(stress) // 4].mean()
        assert episode.positions.shape == (7, 16, 3) and episode.actions.shape == (6, 3)
        assert np.all(episode.actions[:, 2] < 0)  # the grippers pull down
        assert episode.force[-1] > episode.force[0]  # the cloth tightens over the sphere
        radius = TINY.scene.sphere_radius_m
        # graph nodes stay outside the sphere (up to the documented penetration tolerance)
        assert np.linalg.norm(episode.positions, axis=-1).min() > radius - TINY.scene.max_penetration_m
    assert soft.ec[1][0] < medium.ec[1][0] < stiff.ec[1][0]
    assert soft.force[-1] < stiff.force[-1]


def test_stiffer_textile_pulls_harder_at_the_same_stretch(tiny_episodes):
    soft, stiff = tiny_episodes[20.0], tiny_episodes[119.0]
    strain = min(soft.stretch_strain[-1], stiff.stretch_strain[-1]) * 0.8
    assert np.interp(strain, stiff.stretch_strain, stiff.stretch_stress) > np.interp(strain, soft.stretch_strain, soft.stretch_stress)


def test_episode_file_round_trip(tmp_path, tiny_episodes):
    episode = tiny_episodes[60.0]
    path = storage.episode_path(tmp_path, 60.0)
    storage.write_episode(path, episode, TINY, "abc")
    back = storage.read_episode(path)
    for field in ("positions", "actions", "force_vectors", "force", "stretch_strain", "stretch_stress"):
        np.testing.assert_array_equal(getattr(back, field), getattr(episode, field))
    assert back.ec.keys() == episode.ec.keys() and storage.stored_hash(path) == "abc"


def test_unstable_setting_raises_with_k():
    # An explicit damping far above what this step size can integrate: the cloth blows up.
    unstable = dataclasses.replace(TINY, scene=dataclasses.replace(TINY.scene, cloth_mass_kg=1e-4), stretch_dt=1 / 60)
    with pytest.raises(SimulationError, match="k=50"):
        context_stretch(50.0, unstable)


def test_simulate_all_reuses_matching_episodes_and_reports_failures(tmp_path, tiny_episodes):
    storage.write_episode(storage.episode_path(tmp_path, 20.0), tiny_episodes[20.0], TINY, config_hash(TINY))
    storage.episode_path(tmp_path, 999.0).write_bytes(b"stale")
    impossible = dataclasses.replace(TINY, sigma_max_pa=1e9)  # can never be reached: every new k fails
    run = simulate_all([20.0], TINY, tmp_path, workers=1)
    assert run.reused == [20.0] and not run.failures and not storage.episode_path(tmp_path, 999.0).exists()
    assert timings(run) == {"simulated": [], "reused": [20.0], "wall_s_total": 0.0}
    run = simulate_all([20.0], impossible, tmp_path, workers=1)
    assert list(run.failures) == [20.0] and "k=20" in run.failures[20.0]
    summary = summarize(run)
    assert summary["failures"][0]["k"] == 20.0
    # the clock goes to the timings alone: the summary holds what the physics gave
    assert [t["k"] for t in timings(run)["simulated"]] == [20.0] and "wall_s" not in str(summary)


def test_same_params_give_identical_episodes_and_identical_file_bytes(tmp_path, tiny_episodes):
    first = tiny_episodes[60.0]
    storage.write_episode(tmp_path / "first.h5", first, TINY, config_hash(TINY))
    again = simulate_textile(60.0, TINY)  # a second simulation, seconds later: no clock reaches the file
    np.testing.assert_array_equal(again.positions, first.positions)
    np.testing.assert_array_equal(again.force, first.force)
    np.testing.assert_array_equal(again.ec[5], first.ec[5])
    storage.write_episode(tmp_path / "again.h5", again, TINY, config_hash(TINY))
    assert (tmp_path / "again.h5").read_bytes() == (tmp_path / "first.h5").read_bytes()


def test_a_failing_textile_is_reported_with_its_k_and_the_others_are_kept(tmp_path, tiny_episodes):
    # A strain limit between what k = 119 and k = 20 need to reach σ_max: only the soft one fails.
    limit = (tiny_episodes[20.0].stretch_strain.max() + tiny_episodes[119.0].stretch_strain.max()) / 2
    cfg = dataclasses.replace(TINY, max_stretch_strain=float(limit))
    run = simulate_all([20.0, 119.0], cfg, tmp_path, workers=2)
    assert list(run.failures) == [20.0] and "k=20" in run.failures[20.0] and "never reached" in run.failures[20.0]
    assert list(run.episodes) == [119.0] and storage.episode_path(tmp_path, 119.0).is_file()
    assert not storage.episode_path(tmp_path, 20.0).exists()
    summary = summarize(run)
    assert summary["n_textiles"] == 1 and summary["failures"][0]["k"] == 20.0


def test_a_crimped_textile_is_simulated_stored_and_summarised_with_its_stiffening(tmp_path, tiny_episodes):
    crimped = TextileSpec(60.0, crimp=0.5, damping=0.8)
    assert config_hash(TINY, TextileSpec(60.0)) == config_hash(TINY)  # today's textiles keep their digest
    assert config_hash(TINY, crimped) != config_hash(TINY)
    assert config_hash(TINY, TextileSpec(150.0)) != config_hash(TINY)  # stiffer than task_stable_k: 2 substeps
    run = simulate_all([crimped], TINY, tmp_path, workers=1)
    episode = run.episodes[60.0]
    assert (episode.crimp, episode.damping) == (0.5, 0.8) and episode.task_strain > 0 and episode.approach_m > 0
    entry = summarize(run)["textiles"][0]
    assert entry["crimp"] == 0.5 and entry["ec_rises"] is True and entry["ec_last_over_first"] > 1.2
    assert np.all(np.diff(episode.ec[5]) > 0)  # e_1 < … < e_5: it stiffens, as a knit does
    flat = SimulationRun(episodes={60.0: tiny_episodes[60.0]})
    assert set(summarize(flat)["textiles"][0]) == {"k", "force_at_amax_n", "ec1_pa", "steps"}  # as before
    assert simulate_all([crimped], TINY, tmp_path, workers=1).reused == [60.0]


@pytest.mark.slow
def test_a_tiny_profile_that_stiffens_simulates_end_to_end_and_its_crimped_textiles_ec_rises(tmp_path):
    """The simulate stage on the tiny profile with profiles/stiffening.yaml's crimp settings: every
    textile a crimped cloth, stable, its EC rising with stress (e_1 < … < e_5), as the summary says;
    a flat cloth at k = 119 on this file's tiny scene, by contrast, has an EC that falls (today's
    default cloth at k = 20 rises 1.5×: studies/sim_stiffening_table1)."""
    import json

    import yaml

    from elastic_context.config import profile_params
    from elastic_context.stages import simulate as stage

    merged, _ = profile_params("tiny")
    merged["simulate"].update(n_ec=[1, 2, 5], crimp_max=1.0, max_approach_m=0.4, max_stretch_strain=3.0)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(merged))
    summary, _ = stage.run(tmp_path / "params.yaml", tmp_path / "sim")
    assert summary["failures"] == [] and summary["n_textiles"] == 4
    assert [round(t["crimp"], 3) for t in summary["textiles"]] == [0.5, 0.25, 0.75, 0.125]  # Halton base 2
    assert summary["ec_rises"] == 4 and all(t["ec_last_over_first"] > 1 for t in summary["textiles"])
    assert json.loads((tmp_path / "sim" / "summary.json").read_text()) == summary
    flat = simulate_textile(119.0, TINY)  # today's flat cloth on the tiny scene, at its stiffest k
    assert flat.ec[5][-1] < flat.ec[5][0]
