"""Where fanned-out work runs: local processes (the default) or the workers of a Dask cluster.

The compute setting is the environment variable `ELASTIC_CONTEXT_SCHEDULER`, not a param: an
address says where a cluster lives, not what is computed, and the same params must give the same
outputs on either.
- unset or empty: a local process pool (`local_pool`: a fresh interpreter imports what the tasks
  run once, and each worker is forked from it; no state is shared with the caller), with the
  stage's own worker count. Nothing to start.
- `tcp://host:8786`: that Dask scheduler. Its workers run the tasks (their number is the
  cluster's; the stage's worker count is not used). Workers must run this project's code: start
  them from the same checkout and environment (README, "Running on a cluster"); a worker running
  other simulator code is refused (`code_digest`).
- `tls://host:8786`: the same over mutual TLS, with the client certificate of
  `ELASTIC_CONTEXT_TLS_DIR` (`dask_tls`).

Both are `concurrent.futures`-style executors: `submit(fn, *args)` → future, `as_completed`,
`future.result()`. A Dask task whose worker dies is rerun on another worker by the scheduler.
"""

from __future__ import annotations

import functools
import gc
import hashlib
import multiprocessing
import os
import sys
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as local_as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from elastic_context.cluster import dask_tls
from elastic_context.errors import ComputeError

SCHEDULER_ENV = "ELASTIC_CONTEXT_SCHEDULER"
CONNECT_TIMEOUT_S = 20


@dataclass
class Executor:
    """A pool's `submit` and the matching `as_completed`, and where the work runs (for messages)."""

    submit: Callable[..., Any]
    as_completed: Callable[..., Iterator]
    where: str
    scatter: Callable[[Any], Any] = lambda data: data  # data every task reads: sent to each worker once


def scheduler_address() -> str | None:
    return os.environ.get(SCHEDULER_ENV, "").strip() or None


@functools.cache
def code_digest(package_dir: Path | None = None) -> str:
    """A digest of every source of this package that changes a result: the Python modules and the
    C++ kernels (their build flags are in models/fused.py). Equal on a client and a worker that run
    the same code. Read once per process: the code a process runs does not change under it."""
    root = package_dir or Path(__file__).resolve().parents[1]  # the package, above cluster/
    digest = hashlib.sha256()
    for path in sorted([*root.rglob("*.py"), *root.rglob("*.cpp")]):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def where_this_runs() -> str:
    """`dask worker <name>` inside a Dask task, else `local process` (for run provenance)."""
    if "distributed" in sys.modules:
        from distributed import get_worker

        try:
            return f"dask worker {get_worker().name}"
        except ValueError:  # not inside a task
            pass
    return "local process"


def worker_code_digest() -> str:
    """`code_digest` as a worker computes it (a module-level function: a worker runs its own copy)."""
    return code_digest()


def module_of(function: Callable) -> str:
    """The module that defines `function` (through `functools.partial`), for `local_pool`'s `imports`."""
    while isinstance(function, functools.partial):
        function = function.func
    return function.__module__


def _start_worker(environment: dict[str, str], initializer: Callable | None, initargs: tuple) -> None:
    # what the server imported lives as long as the worker: frozen, the collector's full passes leave it out
    gc.freeze()
    os.environ.clear()
    os.environ.update(environment)
    if initializer is not None:
        initializer(*initargs)


def local_pool(workers: int, imports: tuple[str, ...], initializer: Callable | None = None,
               initargs: tuple = ()) -> ProcessPoolExecutor:
    """`workers` local processes that start with `imports` (the modules the tasks run) imported.

    A fresh interpreter per worker would import torch, PyG and Lightning once per worker, several
    seconds each; here one server process (multiprocessing's `forkserver`, started once per process,
    with the imports of its first pool) imports them and forks each worker from itself. The server
    never computes, so a worker starts as a fresh interpreter would: no thread pool, no open file,
    nothing of the caller's state. It takes the caller's environment as it is at the pool's creation
    (the server's is that of its own start), then runs `initializer(*initargs)`."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([name for name in imports if name != "__main__"])
    return ProcessPoolExecutor(max_workers=max(workers, 1), mp_context=context, initializer=_start_worker,
                               initargs=(dict(os.environ), initializer, initargs))


@contextmanager
def executor(workers: int, imports: tuple[str, ...] = ()) -> Iterator[Executor]:
    """Local processes (`local_pool`, started with `imports`) or the Dask cluster's workers."""
    address = scheduler_address()
    if address is None:
        with local_pool(workers, imports) as pool:
            yield Executor(pool.submit, local_as_completed, f"{workers} local process(es)")
        return
    from distributed import Client
    from distributed import as_completed as dask_as_completed

    security = dask_tls.security() if address.startswith("tls://") else None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, security=security)
    except (OSError, TimeoutError) as error:
        raise ComputeError(f"{SCHEDULER_ENV}={address}: no Dask scheduler reachable ({error})") from None
    with client:
        digests = client.run(worker_code_digest)  # {worker address: digest}, on every worker
        mine = code_digest()
        stale = sorted(worker for worker, digest in digests.items() if digest != mine)
        if not digests:
            raise ComputeError(f"{SCHEDULER_ENV}={address}: the scheduler has no workers")
        if stale:
            raise ComputeError(f"{SCHEDULER_ENV}={address}: worker(s) {', '.join(stale)} run other elastic_context "
                               "code than this checkout; start them from it (README, Running on a cluster)")

        def submit(fn, *args):
            return client.submit(fn, *args, pure=False)

        def scatter(data):
            return client.scatter([data], broadcast=True)[0]  # one future: a bare list would scatter per element

        yield Executor(submit, dask_as_completed, f"Dask scheduler {address} ({len(digests)} workers)", scatter)
