"""Property: the recording loader, fed random corruptions of a valid file, either returns valid data
or raises the project's own DataError — never a crash from inside h5py/numpy, never a wrong curve."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elastic_context.config import RealConfig
from elastic_context.data import real
from elastic_context.errors import DataError
from synthetic import trial_arrays, write_recording

CFG = RealConfig()


def valid_trials():
    return {"video2": trial_arrays(300.0, 0.1), "video3": trial_arrays(300.0, 0.1)}


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(offset=st.floats(0.0, 1.0), length=st.integers(1, 4096), byte=st.integers(0, 255),
       truncate=st.booleans())
def test_byte_level_corruption_gives_valid_data_or_data_error(tmp_path_factory, offset, length, byte, truncate):
    directory = tmp_path_factory.mktemp("corrupt")
    path = write_recording(directory / "outputData_A B Rib X.h5", valid_trials())
    data = bytearray(path.read_bytes())
    start = int(offset * (len(data) - 1))
    if truncate:
        data = data[:start]
    else:
        data[start:start + length] = bytes([byte]) * len(data[start:start + length])
    path.write_bytes(bytes(data))
    try:
        textile = real.build_textile(real.read_recording(path), CFG)
    except DataError:
        return
    for trial in textile.trials:  # whatever survived must be a physically valid curve
        assert np.all(np.isfinite(trial.step_force)) and np.all(np.diff(trial.curve_stress) > 0)
        np.testing.assert_allclose(trial.ec[1], 300.0, rtol=0.05)


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(scale=st.sampled_from([np.nan, np.inf, -1.0, 0.0, 1e12]), where=st.sampled_from(["forces", "traj", "clamp", "fabric"]),
       fraction=st.floats(0.0, 1.0))
def test_value_corruption_gives_valid_data_or_data_error(tmp_path_factory, scale, where, fraction):
    forces, traj = trial_arrays(300.0, 0.1)
    forces, traj = forces.copy(), traj.copy()
    clamp, fabric = 35.5, 100.0
    cut = int(fraction * forces.size)
    if where == "forces":
        forces[cut:] = forces[cut:] * scale
    elif where == "traj":
        traj[:, :, cut:] = traj[:, :, cut:] * scale
    elif where == "clamp":
        clamp = clamp * scale
    else:
        fabric = fabric * scale
    directory = tmp_path_factory.mktemp("values")
    path = write_recording(directory / "outputData_A B Rib X.h5", {"video2": (forces, traj)},
                           fabric_px=fabric, clamp_px=clamp)
    try:
        textile = real.build_textile(real.read_recording(path), CFG)
    except DataError:
        return
    for trial in textile.trials:
        assert np.all(np.isfinite(trial.step_force)) and np.all(np.isfinite(trial.ec[5]))
        assert np.all(trial.ec[5] > 0)


@pytest.mark.parametrize("fraction, length, what", [
    (0.10546875, 57, "57 zero bytes at 10.5 %: once bent EC_1 by 9 % (a tracking glitch)"),
    (0.4429, 1023, "a 128-frame run of zeros in the bottom clamp's y: once gave EC_1 = 179 instead of 300"),
    (0.5008, 1023, "a 128-frame run of zeros in the top clamp's y: once gave EC_1 = 112"),
    (0.0868, 2048, "a 256-frame run of zero forces: once gave EC_1 = 277, then a jump back to the ramp"),
])
def test_runs_of_zeroed_bytes_that_once_bent_the_curve_silently(tmp_path, fraction, length, what):
    path = write_recording(tmp_path / "outputData_A B Rib X.h5", valid_trials())
    data = bytearray(path.read_bytes())
    start = int(fraction * (len(data) - 1))
    data[start:start + length] = bytes(length)
    path.write_bytes(bytes(data))
    try:
        textile = real.build_textile(real.read_recording(path), CFG)
    except DataError:
        return
    for trial in textile.trials:
        np.testing.assert_allclose(trial.ec[1], 300.0, rtol=0.05, err_msg=what)
