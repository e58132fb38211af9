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
