"""Loading real recordings: exact synthetic physics, the documented exclusions, bad input, real-file facts."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from elastic_context.cli import main as cli_main
from elastic_context.config import RealConfig
from elastic_context.data import real
from elastic_context.data import real_records
from elastic_context.data import real_samples as rs
from elastic_context.data.real_dataset import read_dataset, write_dataset
from elastic_context.errors import DataError
from synthetic import trial_arrays, write_recording, write_textile

REAL_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "stitch-by-stitch"
CFG = RealConfig(sigma_max=180.0)


def test_linear_synthetic_textile_has_its_modulus_as_ec(tmp_path):
    write_textile(tmp_path, "Acrylic Yarn Garter X", modulus=400.0, n_trials=3)
    result = real.load_directory(tmp_path, CFG)
    (textile,) = result.textiles
    assert (textile.yarn, textile.stitch, textile.direction) == ("Acrylic Yarn", "Garter", "X")
    assert textile.width_m == pytest.approx(0.1)
    assert [t.name for t in textile.trials] == ["video2", "video3"]
    assert textile.excluded[0][0] == "video1" and "conditioning" in textile.excluded[0][1]
    for trial in textile.trials:
        assert trial.l0_m == pytest.approx(0.05)
        for n in range(1, 6):
            # forces are rounded to 0.01 N like the gauge: 0.3 % tolerance
            np.testing.assert_allclose(trial.ec[n], 400.0, rtol=3e-3)
        assert trial.step_strain.size == 33 and trial.step_strain[0] == 0.0
        assert trial.step_force[-1] == pytest.approx(400.0 * 1.0 * 0.1, rel=2e-2)


def test_four_point_files_and_outliers(tmp_path):
    forces, traj = trial_arrays(300.0, 0.1, points=4)
    forces = forces.copy()
    forces[[100, 250]] += 8.0  # two gauge misreads
    write_recording(tmp_path / "outputData_Pearlized Cotton Rib Y.h5", {"video2": (forces, traj)})
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    (trial,) = textile.trials
    assert trial.n_outliers == 2
    np.testing.assert_allclose(trial.ec[1], 300.0, rtol=3e-3)


def test_preloaded_trial_is_excluded_and_listed(tmp_path):
    good = trial_arrays(300.0, 0.1)
    preloaded = trial_arrays(300.0, 0.1, preload_n=0.5)
    write_recording(tmp_path / "outputData_A B Seed X.h5", {"video2": good, "video3": preloaded})
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    assert [t.name for t in textile.trials] == ["video2"]
    assert textile.excluded == (("video3", "starts pre-loaded: first frames missing (real.exclude_preloaded)"),)


def test_trial_below_sigma_max_is_skipped_while_textile_keeps_a_usable_one(tmp_path):
    weak = trial_arrays(100.0, 0.1, max_strain=1.0)  # reaches 100 N/m < 180
    write_recording(tmp_path / "outputData_A B Rib X.h5", {"video2": trial_arrays(300.0, 0.1), "video3": weak})
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    assert [t.name for t in textile.trials] == ["video2"]
    assert "never reaches sigma_max = 180 N/m" in textile.excluded[0][1]


def test_nan_trial_is_skipped(tmp_path):
    forces, traj = trial_arrays(300.0, 0.1)
    traj = traj.copy()
    traj[:, :, 10:] = np.nan
    write_recording(tmp_path / "outputData_A B Rib X.h5", {"video2": trial_arrays(300.0, 0.1), "video3": (forces, traj)})
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    assert "finite frames" in dict(textile.excluded)["video3"]


@pytest.mark.parametrize("missing", ["forces", "traj", "clampSize"])
def test_missing_datasets_are_named(tmp_path, missing):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, skip=(missing,))
    write_textile(tmp_path, "A B Garter Y", modulus=300.0)
    result = real.load_directory(tmp_path, CFG)
    assert [t.sample_id for t in result.textiles] == ["A B Garter Y"]
    ((sample_id, reason),) = result.excluded_textiles
    assert sample_id == "A B Garter X" and missing in reason


def test_non_hdf5_and_truncated_files_are_excluded_with_their_name(tmp_path):
    write_textile(tmp_path, "A B Garter Y", modulus=300.0)
    (tmp_path / "outputData_notes.h5").write_text("this is not HDF5")
    source = write_textile(tmp_path, "A B Rib Y", modulus=300.0)
    data = source.read_bytes()
    source.write_bytes(data[: len(data) // 3])
    result = real.load_directory(tmp_path, CFG)
    reasons = dict(result.excluded_textiles)
    assert set(reasons) == {"notes", "A B Rib Y"}
    assert all("HDF5" in why or "corrupt" in why for why in reasons.values())


def test_missing_empty_and_unusable_directories_raise(tmp_path):
    with pytest.raises(DataError, match="no such directory"):
        real.load_directory(tmp_path / "absent", CFG)
    with pytest.raises(DataError, match="no \\*.h5 recordings"):
        real.load_directory(tmp_path, CFG)
    (tmp_path / "outputData_x.h5").write_bytes(b"\x00" * 10)
    with pytest.raises(DataError, match="no usable recording"):
        real.load_directory(tmp_path, CFG)


def test_dataset_round_trip(tmp_path):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=3)
    result = real.load_directory(tmp_path, CFG)
    write_dataset(tmp_path / "out" / "dataset.h5", result.textiles, 180.0, 5, 33)
    textiles, meta = read_dataset(tmp_path / "out" / "dataset.h5")
    assert meta["n_ec_max"] == 5 and meta["sigma_max"] == 180.0
    (before,), (after,) = result.textiles, textiles
    assert [t.name for t in after.trials] == [t.name for t in before.trials]
    np.testing.assert_array_equal(after.trials[0].step_force, before.trials[0].step_force)
    np.testing.assert_array_equal(after.trials[1].ec[3], before.trials[1].ec[3])
    assert after.excluded == before.excluded


def test_split_is_stratified_by_stitch_and_seeded(tmp_path):
    for stitch in ("Garter", "Rib", "Seed", "Stockinette"):
        for yarn in ("Acrylic Yarn", "Pearlized Cotton"):
            for direction in ("X", "Y"):
                write_textile(tmp_path, f"{yarn} {stitch} {direction}", modulus=300.0, n_trials=2)
    textiles = real.load_directory(tmp_path, CFG).textiles
    train, test = rs.split_textiles(textiles, seed=3, folds=4)
    assert len(test) == 4 and len(train) == 12 and not set(train) & set(test)
    assert sorted(t.split()[-2] for t in test) == ["Garter", "Rib", "Seed", "Stockinette"]
    assert rs.split_textiles(textiles, seed=3, folds=4) == (train, test)
    # seeds 0-3 are one repetition: every textile tested exactly once; 4-7 another, dealt afresh
    for repetition in (0, 1):
        tested = [i for fold in range(4) for i in rs.split_textiles(textiles, 4 * repetition + fold, 4)[1]]
        assert sorted(tested) == sorted(t.sample_id for t in textiles)
    assert rs.split_textiles(textiles, 4, 4)[1] != rs.split_textiles(textiles, 0, 4)[1]
    with pytest.raises(DataError, match="train_real.stitch_folds"):
        rs.split_textiles(textiles[:3], 0, 4)


def test_forecast_inputs_never_reveal_the_trial_end(tmp_path):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=3)
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    samples = rs.training_samples([textile], n_ec=2, model="mlp", sigma_max=CFG.sigma_max)
    # features are [strain, log e_1, log e_2] only: no step index, no per-trial step size
    assert samples.features.shape[1] == 3
    np.testing.assert_allclose(samples.features[:33, 0], textile.trials[1].step_strain)


def test_reference_is_exact_for_a_linear_material(tmp_path):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=3)
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    context, targets, same = rs.test_pairs(textile)
    assert not same and context.name == "video2"
    for n in (1, 3):
        predicted = rs.ec_reference_force(targets[0].step_strain, context, textile.width_m, n, 180.0)
        np.testing.assert_allclose(predicted, targets[0].step_force, atol=0.05)


def test_inspect_cli_prints_json_summary(tmp_path, capsys):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=1)  # single-trial file
    write_textile(tmp_path, "A B Rib Y", modulus=500.0, n_trials=3, points=4)
    code = cli_main(["real", "inspect", str(tmp_path), "--keep-conditioning"])
    payload = json.loads(capsys.readouterr().out)
    assert code == 0
    ids = [t["sample_id"] for t in payload["textiles"]]
    assert ids == ["A B Garter X", "A B Rib Y"]
    assert payload["textiles"][0]["trials_kept"] == ["video1"]


def test_inspect_cli_missing_directory_exits_2(tmp_path, capsys):
    code = cli_main(["real", "inspect", str(tmp_path / "nope")])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == "" and "no such directory" in captured.err


def test_facts_of_the_shared_stitch_by_stitch_files():
    """Facts of the 16 public files (docs/data.md) (CI has shared/ beside the clone)."""
    files = sorted(REAL_DIR.glob("*.h5"))
    assert len(files) == 16, f"expected the 16 shared recordings in {REAL_DIR} (shared/ beside the clone, as in CI)"
    points = {}
    for path in files:
        with h5py.File(path, "r") as handle:
            points[real.sample_id_from_path(path)] = handle["video1/traj"].shape[0]
    assert points.pop("Pearlized Cotton Rib Y") == 4 and set(points.values()) == {7}
    result = real.load_directory(REAL_DIR, CFG)
    summary = real.summarize(result)
    assert summary["n_textiles"] == 16 and not summary["excluded_textiles"]
    assert summary["ec1_within_sample_cv_median"] < 0.02
    assert summary["ec1_between_sample_cv"] > 0.5
    preloaded = [(path.name, raw.name) for path in files for raw in real.read_recording(path).trials
                 if real.is_preloaded(raw, CFG)]
    assert len(preloaded) == 5


def test_monotone_cubic_reference_is_exact_for_a_linear_material_and_the_line_for_one_point(tmp_path):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=3)
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    context, targets, _ = rs.test_pairs(textile)
    strain = targets[0].step_strain
    for n in (1, 2, 5):  # collinear EC points: the cubic is their line, and so is its continuation
        np.testing.assert_allclose(rs.pchip_reference_force(strain, context, textile.width_m, n, 180.0),
                                   targets[0].step_force, atol=0.05)
    np.testing.assert_allclose(rs.pchip_reference_stress(strain, context, 1, 180.0), strain * context.ec[1][0])


def test_monotone_cubic_reference_passes_through_the_ec_points_and_continues_along_its_end_tangent(tmp_path):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=3, curvature=2.0)  # stiffening curve
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    context = textile.trials[0]
    strains, stresses = rs.ec_points(context, 4, 180.0)
    np.testing.assert_allclose(stresses, [0.0, 45.0, 90.0, 135.0, 180.0])
    np.testing.assert_allclose(rs.pchip_reference_stress(strains, context, 4, 180.0), stresses, atol=1e-9)
    grid = np.linspace(0.0, 2.0 * strains[-1], 400)
    stress = rs.pchip_reference_stress(grid, context, 4, 180.0)
    assert stress[0] == 0.0 and np.all(np.diff(stress) >= 0)  # zero at zero strain, monotone
    beyond = grid[grid > strains[-1]]
    slopes = np.diff(rs.pchip_reference_stress(beyond, context, 4, 180.0)) / np.diff(beyond)
    np.testing.assert_allclose(slopes, slopes[0], rtol=1e-9)  # a straight continuation


def test_ec_curve_inputs_are_the_strain_relative_to_the_last_ec_point(tmp_path):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=3)
    (textile,) = real.load_directory(tmp_path, CFG).textiles
    context = textile.trials[0]
    strain = np.array([0.0, 0.3, 0.6, 1.2])
    features, base = rs.model_inputs("ec_curve", strain, context, 3, 180.0)
    last = 180.0 / context.ec[3][-1]
    np.testing.assert_allclose(features[:, 0], strain / last)
    np.testing.assert_allclose(base, rs.pchip_reference_stress(strain, context, 3, 180.0))
    features, base = rs.model_inputs("ec_curve", strain, context, 0, 180.0)  # no EC: the strain itself, no base
    np.testing.assert_allclose(features[:, 0], strain)
    np.testing.assert_allclose(base, 0.0)
    features, base = rs.model_inputs("mlp", strain, context, 2, 180.0)
    np.testing.assert_allclose(features[1], [0.3, *np.log(context.ec[2])])
    np.testing.assert_allclose(base, 0.0)


def test_a_file_with_only_the_conditioning_stretch_names_the_flag_that_keeps_it(tmp_path, capsys):
    write_textile(tmp_path, "A B Garter X", modulus=300.0, n_trials=1)
    code = cli_main(["real", "inspect", str(tmp_path)])
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1
    assert "video1: conditioning first stretch" in error and "--keep-conditioning" in error
    assert "real.exclude_conditioning: false" in error


def test_calibration_pairs_are_every_ordered_trial_pair_or_the_first_trial_as_context():
    def trial(name):
        return real_records.Trial(name, 0.1, 0, np.zeros(2), np.zeros(2), {}, np.zeros(2), np.zeros(2))

    def names(pairs):
        return [(c.name, t.name) for c, t in pairs]

    three = real_records.Textile("s", "yarn", "stitch", "X", 0.05, (trial("a"), trial("b"), trial("c")))
    assert names(rs.calibration_pairs(three, "every")) == [("a", "b"), ("a", "c"), ("b", "a"), ("b", "c"),
                                                            ("c", "a"), ("c", "b")]
    assert names(rs.calibration_pairs(three, "first")) == [("a", "b"), ("a", "c")]
    one = real_records.Textile("s", "yarn", "stitch", "X", 0.05, (trial("a"),))
    assert names(rs.calibration_pairs(one, "every")) == names(rs.calibration_pairs(one, "first")) == [("a", "a")]
