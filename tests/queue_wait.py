"""Waiting for DVC's experiment queue to finish, its state read in this process: what `dvc queue
status` reads (`experiments.celery_queue.status()`), without a new DVC process (a second or more of
CPU) every poll. A test still asserts on the command's own output once the queue is done."""

from __future__ import annotations

import time
from pathlib import Path

UNFINISHED = {"Running", "Queued"}


def queue_states(root: Path) -> list[str]:
    """Each queued experiment's status, as `dvc queue status` lists them."""
    from dvc.repo import Repo

    with Repo(str(root)) as repo:
        return [entry["status"] for entry in repo.experiments.celery_queue.status()]


def wait_until_done(root: Path, timeout_s: float, poll_s: float = 2.0) -> list[str]:
    """Until no experiment of `root`'s queue is running or queued: their statuses. Fails after
    `timeout_s` naming what is left."""
    deadline = time.monotonic() + timeout_s
    while UNFINISHED & set(states := queue_states(root)):
        assert time.monotonic() < deadline, f"{root}: the queue still holds {states} after {timeout_s:.0f} s"
        time.sleep(poll_s)
    return states
