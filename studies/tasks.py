"""A study's tasks on N processes, resumable into a JSONL: the one loop the parallel studies share.

`run_tasks` runs `work(task)` for every task whose key the JSONL does not hold yet, appends each
row as it arrives (so a rerun resumes), prints progress with an ETA and returns the rows of the
tasks asked for, in their order. `work` and `initializer` must be importable by name (a module of
the study, never its `__main__.py`: a worker process imports what it runs by its qualified name,
and `python -m studies.<name>` runs `__main__.py` under a name no child can import). `preload` names
the modules the tasks import as they run (a work module imports torch and the training code only
there, so that the study's own process, which only names the tasks, stays light): a pool's server
imports them once and every worker starts with them, instead of each worker importing them again
(several seconds each). With one job, or one task, it runs in this process. A task that raises, or
a worker that dies or cannot start, stops the study with one line naming the task and the cause
(`StudyError`); the rows already written stay.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable

from elastic_context.cluster import compute
from elastic_context.errors import ElasticContextError


class StudyError(RuntimeError):
    """A study that cannot finish: its message is the one line the user sees."""


def read_rows(out: Path) -> list[dict]:
    if not out.is_file():
        return []
    lines, rows = out.read_text(encoding="utf-8").splitlines(), []
    for number, line in enumerate(lines, start=1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                if number == len(lines):
                    break  # a last line cut by a kill: that task runs again
                raise StudyError(f"{out}:{number}: not a JSON row") from None
    return rows


def run_tasks(tasks: list[dict], work: Callable[[dict], Any], out: Path | None, jobs: int, key: Callable[[dict], str],
              initializer: Callable | None = None, initargs: tuple = (), unit: str = "runs",
              preload: tuple[str, ...] = ()) -> list[dict]:
    """The rows of `tasks` in their order (module docstring): `work(task)` gives one row (a dict) or
    a list of rows, each of which `key` maps to its task's key. `out` None: nothing is kept between
    runs (a study that measures its tasks side by side in one run)."""
    done = read_rows(out) if out is not None else []
    keys = {key(row) for row in done}
    todo = [task for task in tasks if key(task) not in keys]
    if out is not None:
        print(f"{len(tasks) - len(todo)} of {len(tasks)} {unit} already in {out}; {len(todo)} to go", flush=True)
        out.parent.mkdir(parents=True, exist_ok=True)
    new: list[dict] = []
    if todo:
        started = time.monotonic()
        with open(out, "a", encoding="utf-8") if out is not None else contextlib.nullcontext() as handle:
            def keep(index: int, result: Any) -> None:
                for row in result if isinstance(result, list) else [result]:
                    new.append(row)
                    if handle is not None:
                        handle.write(json.dumps(row) + "\n")
                if handle is not None:
                    handle.flush()
                elapsed = time.monotonic() - started
                print(f"  {index}/{len(todo)} {unit}, {elapsed:.0f} s, ETA {elapsed / index * (len(todo) - index):.0f} s",
                      flush=True)

            if jobs == 1 or len(todo) == 1:
                if initializer is not None:
                    initializer(*initargs)
                for index, task in enumerate(todo, start=1):
                    try:
                        result = work(task)
                    except Exception as error:
                        raise StudyError(f"task {key(task)} failed: {type(error).__name__}: {first_line(error)}") from error
                    keep(index, result)
            else:
                _in_pool(todo, work, min(jobs, len(todo)), key, initializer, initargs, keep, preload)
    order = {key(task): index for index, task in enumerate(tasks)}
    rows = read_rows(out) if out is not None else new
    return sorted((row for row in rows if key(row) in order), key=lambda row: order[key(row)])


# A worker killed mid-task leaves its queues' semaphores to multiprocessing's resource tracker, which
# removes them at exit and warns that it did: the tracker takes this process's -W options when it starts.
QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"


def _in_pool(todo, work, jobs, key, initializer, initargs, keep, preload) -> None:
    if QUIET_TRACKER not in sys.warnoptions:
        sys.warnoptions.append(QUIET_TRACKER)
    imports = (*preload, *(compute.module_of(f) for f in (work, initializer) if f is not None))
    pool = compute.local_pool(jobs, imports, initializer, initargs)
    try:
        pending = {pool.submit(work, task): task for task in todo}
        index = 0
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)  # each row is written as it arrives
            failed = None
            for future in sorted(finished, key=lambda f: f.exception() is not None):  # the good rows first
                task = pending.pop(future)
                error = future.exception()
                if error is None:
                    index += 1
                    keep(index, future.result())
                elif failed is None:
                    failed = (task, error)
            if failed is not None:
                task, error = failed
                if isinstance(error, BrokenProcessPool):
                    raise StudyError(f"task {key(task)}: a worker process died or could not start "
                                     f"({first_line(error)})") from error
                raise StudyError(f"task {key(task)} failed: {type(error).__name__}: {first_line(error)}") from error
    finally:
        # the other workers: stopped rather than waited for (Python 3.11's executor has no public
        # terminate), then the executor closed, so that nothing is left to warn about at exit
        processes = list((getattr(pool, "_processes", None) or {}).values())
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=10)
        pool.shutdown(wait=True, cancel_futures=True)


def first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0][:300] if text else "no message"


def main_guard(name: str, main: Callable[[], int]) -> int:
    """`main()`, with a StudyError, or a project error a user can fix (a missing dataset, a bad params
    value), as one line on stderr and exit status 1."""
    try:
        return main()
    except (StudyError, ElasticContextError) as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return 1
