"""Atomic outputs: a failed or killed writer never leaves a file that a rerun would trust."""

import pytest
import torch

from elastic_context.io import atomic_path, remove_stale_temporaries, save_torch_atomic, write_text_atomic


def test_a_failing_writer_keeps_the_old_file_and_removes_its_temporary(tmp_path):
    target = tmp_path / "out.json"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed half way")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_stale_temporaries_of_a_killed_writer_are_removed_and_nothing_else(tmp_path):
    (tmp_path / ".k20.h5.x1y2.h5.tmp").write_bytes(b"half an episode")
    (tmp_path / "k20.h5").write_bytes(b"a finished episode")
    removed = remove_stale_temporaries(tmp_path, tmp_path / "missing")
    assert [p.name for p in removed] == [".k20.h5.x1y2.h5.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k20.h5"]


def test_saved_checkpoints_are_byte_identical_for_identical_weights(tmp_path):
    weights = {"w": torch.arange(6.0).reshape(2, 3)}
    save_torch_atomic(tmp_path / "a.pt", weights)
    save_torch_atomic(tmp_path / "b.pt", weights)
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()
    assert torch.equal(torch.load(tmp_path / "a.pt")["w"], weights["w"])


def test_a_file_that_is_not_a_model_of_this_version_is_one_data_error_naming_it(tmp_path):
    import pytest
    import torch

    from elastic_context.errors import DataError
    from elastic_context.io import load_state_dict_or_fail, load_torch_payload, save_torch_atomic

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch archive")
    with pytest.raises(DataError, match=r"garbage\.pt: not a readable model file .*; rerun it"):
        load_torch_payload(garbage, ("state_dict",), "rerun it")
    old = tmp_path / "old.pt"
    save_torch_atomic(old, {"state_dict": {}})
    with pytest.raises(DataError, match=r"old\.pt: not a model of this version \(no variant, hidden\); rerun it"):
        load_torch_payload(old, ("variant", "state_dict", "hidden"), "rerun it")
    assert load_torch_payload(old, ("state_dict",), "rerun it") == {"state_dict": {}}
    narrow = torch.nn.Linear(2, 3)
    with pytest.raises(DataError, match=r"old\.pt: its weights do not fit this version's network \(.*size mismatch"):
        load_state_dict_or_fail(narrow, torch.nn.Linear(2, 4).state_dict(), old, "rerun it")


def test_an_error_of_the_network_itself_is_not_called_a_bad_file(tmp_path):
    """Only what loading raises becomes a DataError: a bug in a module's own code stays a traceback."""
    import pytest
    import torch

    from elastic_context.io import load_state_dict_or_fail

    class Broken(torch.nn.Linear):
        def load_state_dict(self, state, strict=True):
            raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):
        load_state_dict_or_fail(Broken(2, 3), {}, tmp_path / "x.pt", "rerun it")
