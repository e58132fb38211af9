"""The Elastic Context core: hand-computable materials, invariances, noise and bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elastic_context import ec
from elastic_context.cli import main as cli_main


def linear_recording(modulus, l0, area, max_strain=0.5, n=200):
    extension = np.linspace(0.0, max_strain * l0, n)
    force = modulus * (extension / l0) * area
    return force, extension


@settings(max_examples=60, deadline=None)
@given(
    modulus=st.floats(1e2, 1e7),
    l0=st.floats(0.01, 2.0),
    area=st.floats(1e-6, 1e-1),
    n_ec=st.integers(1, 10),
)
def test_linear_material_every_modulus_equals_E(modulus, l0, area, n_ec):
    force, extension = linear_recording(modulus, l0, area)
    strain, stress = ec.stress_strain(force, extension, l0, area)
    sigma_max = 0.9 * stress.max()
    vector = ec.elastic_context(strain, stress, n_ec, sigma_max)
    assert vector.shape == (n_ec,)
    np.testing.assert_allclose(vector, modulus, rtol=1e-9)


def test_hand_computed_two_point_context():
    # Bilinear curve: modulus 100 up to strain 0.1 (σ = 10), then slope 200.
    strain = np.array([0.0, 0.05, 0.1, 0.15, 0.2])
    stress = np.array([0.0, 5.0, 10.0, 20.0, 30.0])
    # σ_1 = 10 at ε = 0.1 → e_1 = 100; σ_2 = 20 at ε = 0.15 → e_2 = 133.33...
    np.testing.assert_allclose(ec.elastic_context(strain, stress, 2, 20.0), [100.0, 20.0 / 0.15])


def test_size_invariance_same_material_two_sample_sizes():
    def j_curve(strain):
        return 2e3 * (np.exp(4.0 * strain) - 1.0)

    contexts = []
    for l0, area in [(0.18, 0.18e-3), (0.5, 2.0e-3)]:
        extension = np.linspace(0, 0.6 * l0, 300)
        force = j_curve(extension / l0) * area
        strain, stress = ec.stress_strain(force, extension, l0, area)
        contexts.append(ec.elastic_context(strain, stress, 5, 1e4))
    np.testing.assert_allclose(contexts[0], contexts[1], rtol=1e-9)


def test_stiffening_j_curve_context_increases_and_n1_is_secant_at_sigma_max():
    a, b, sigma_max = 1e3, 5.0, 3e4
    strain = np.linspace(0, 1.0, 2001)
    stress = a * (np.exp(b * strain) - 1.0)
    vector = ec.elastic_context(strain, stress, 5, sigma_max)
    assert np.all(np.diff(vector) > 0)
    strain_at_max = np.log(sigma_max / a + 1.0) / b  # exact inverse of the J-curve
    (e_1,) = ec.elastic_context(strain, stress, 1, sigma_max)
    assert e_1 == pytest.approx(sigma_max / strain_at_max, rel=1e-4)


def test_one_percent_force_noise_moves_context_less_than_three_percent():
    l0, area, sigma_max = 0.18, 0.18e-3, 3e4
    extension = np.linspace(0, 0.8 * l0, 1500)
    force = 1e3 * (np.exp(5.0 * extension / l0) - 1.0) * area
    clean = ec.elastic_context(*ec.stress_strain(force, extension, l0, area), 5, sigma_max)
    rng = np.random.default_rng(0)
    for _ in range(20):
        noisy = force * (1.0 + 0.01 * rng.standard_normal(force.size))
        strain, stress = ec.stress_strain(ec.smooth(noisy), extension, l0, area)
        vector = ec.elastic_context(strain, stress, 5, sigma_max)
        assert np.max(np.abs(vector / clean - 1.0)) < 0.03


def test_non_monotone_recording_uses_the_monotone_envelope():
    strain = np.array([0.0, 0.1, 0.2, 0.19, 0.3, 0.4, 0.35])
    stress = np.array([0.0, 1.0, 2.0, 1.8, 3.0, 4.0, 3.9])  # a relaxation dip and a post-peak drop
    knot_strain, knot_stress = ec.loading_envelope(strain, stress)
    assert np.all(np.diff(knot_stress) > 0) and np.all(np.diff(knot_strain) > 0)
    (e_1,) = ec.elastic_context(strain, stress, 1, 4.0)
    assert e_1 == pytest.approx(10.0)


def test_n_ec_zero_is_the_empty_no_context_vector():
    strain, stress = np.linspace(0, 1, 10), np.linspace(0, 5, 10)
    assert ec.elastic_context(strain, stress, 0, 1.0).shape == (0,)


@pytest.mark.parametrize(
    "strain, stress, n_ec, sigma_max, message",
    [
        (np.linspace(0, 1, 10), np.linspace(0, 5, 10), 2, 6.0, "maximum .*stress 5"),
        (np.r_[0, np.nan, 1.0], np.array([0, 1, 2.0]), 1, 1.0, "NaN or infinite"),
        (np.array([0, 1, 2.0]), np.r_[0, np.inf, 2.0], 1, 1.0, "NaN or infinite"),
        (np.linspace(0, 1, 10), np.linspace(0, 5, 9), 1, 1.0, "length mismatch"),
        (np.array([0, 1.0]), np.array([0, 1.0]), 1, 1.0, "at least 3 points"),
        (np.linspace(0, 1, 10), np.linspace(0, 5, 10), -1, 1.0, "n_ec must be >= 0"),
        (np.linspace(0, 1, 10), np.linspace(0, 5, 10), 1, -1.0, "sigma_max must be positive"),
        (np.linspace(0.5, 1, 10), np.linspace(3, 5, 10), 5, 5.0, "pre-loaded"),
    ],
)
def test_bad_curves_raise_value_error_naming_the_problem(strain, stress, n_ec, sigma_max, message):
    with pytest.raises(ValueError, match=message):
        ec.elastic_context(strain, stress, n_ec, sigma_max)


@pytest.mark.parametrize("l0, area, message", [(0.0, 1.0, "l0"), (-1.0, 1.0, "l0"), (1.0, 0.0, "area"), (1.0, -2.0, "area")])
def test_bad_geometry_raises(l0, area, message):
    with pytest.raises(ValueError, match=message):
        ec.stress_strain([0, 1, 2], [0, 0.1, 0.2], l0, area)


def test_smooth_keeps_a_cubic_and_handles_short_signals():
    t = np.linspace(-1, 1, 101)
    cubic = 2 * t**3 - t + 0.5
    np.testing.assert_allclose(ec.smooth(cubic), cubic, atol=1e-10)
    short = np.array([1.0, 4.0, 2.0, 5.0, 3.0])  # shorter than the window: window shrinks to 5
    out = ec.smooth(short)
    assert out.shape == short.shape and np.all(np.isfinite(out))
    np.testing.assert_array_equal(ec.smooth([1.0, 2.0]), [1.0, 2.0])


def write_csv(path, extension, force, header="extension_m,force_n"):
    rows = "\n".join(f"{float(e)!r},{float(f)!r}" for e, f in zip(extension, force))
    path.write_text(f"{header}\n{rows}\n")
    return path


def test_cli_prints_one_json_object(tmp_path, capsys):
    force, extension = linear_recording(2e5, 0.18, 0.18e-3, max_strain=1.0, n=400)
    csv = write_csv(tmp_path / "rec.csv", extension, force)
    code = cli_main(["ec", str(csv), "--n-ec", "3", "--sigma-max", "30000"])
    out = capsys.readouterr()
    assert code == 0
    payload = json.loads(out.out)
    assert payload["n_ec"] == 3 and payload["units"] == "Pa" and payload["sigma_max"] == 30000
    np.testing.assert_allclose(payload["ec"], 2e5, rtol=1e-6)


@pytest.mark.parametrize(
    "content, message",
    [
        ("a,b\n1,2\n", "header"),
        ("extension_m,force_n\n0,0\n0.1,x\n", "not a number"),
        ("extension_m,force_n\n0,0\n0.01,1\n0.02,2\n", "above the curve's maximum"),
        ("extension_m,force_n\n0,0\n", "at least 3 points"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    code = cli_main(["ec", str(path), "--smooth-window", "0"])
    out = capsys.readouterr()
    assert code == 2
    assert out.out == ""
    assert len(out.err.strip().splitlines()) == 1 and message in out.err


def test_cli_missing_file_through_console_script(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "elastic_context", "ec", str(tmp_path / "missing.csv")],
        capture_output=True, text=True,
    )
    assert result.returncode == 2 and result.stdout == "" and "no such file" in result.stderr
