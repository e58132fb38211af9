"""The compute setting's cluster mode against a real Dask scheduler and 2 workers on 127.0.0.1.

Each is a separate process started with the `dask` command line, as a user would; everything the
fixture starts is stopped afterwards. The textiles are test_sim's small scene (a few seconds
each), not the tiny profile's (about a minute each), to keep CI's budget.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from elastic_context.cluster import dask_tls
from elastic_context.cluster import compute
from elastic_context.errors import ComputeError
from elastic_context.sim import storage
from elastic_context.sim.dataset import simulate_all
from servers import free_port, start, stop
from test_sim import TINY

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"
KS = [20.0, 40.0, 60.0, 80.0, 100.0, 119.0]
EPISODE_FIELDS = ("positions", "actions", "force_vectors", "force", "stretch_strain", "stretch_stress")

pytestmark = pytest.mark.slow


class LocalCluster:
    """`dask scheduler` and `dask worker` processes on 127.0.0.1 (no nanny: a killed worker stays dead);
    with `certificates` (dask_tls.write_certificates' directory), over mutual TLS."""

    def __init__(self, directory: Path, certificates: Path | None = None):
        self.directory, self.certificates = directory, certificates
        self.address = f"{'tls' if certificates else 'tcp'}://127.0.0.1:{free_port()}"
        self.environment = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
        self.environment.pop(compute.SCHEDULER_ENV, None)
        self.processes: dict = {}  # name → Popen

    def _tls(self, role: str) -> list[str]:
        if self.certificates is None:
            return []
        return ["--tls-ca-file", str(self.certificates / "ca.pem"), "--tls-cert", str(self.certificates / f"{role}.pem"),
                "--tls-key", str(self.certificates / f"{role}-key.pem")]

    def _start(self, name: str, *arguments: str) -> None:
        self.processes[name] = start([str(DASK), *arguments], self.directory / f"{name}.log", env=self.environment)

    def start(self, workers: int) -> "LocalCluster":
        port = self.address.rsplit(":", 1)[1]
        protocol = ["--protocol", "tls"] if self.certificates else []
        self._start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", port, *protocol, "--no-dashboard",
                    *self._tls("scheduler"))
        for index in range(workers):
            self._start(f"worker{index}", "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                        "--name", f"worker{index}", "--local-directory", str(self.directory / f"worker{index}"),
                        *self._tls("worker"))
        from distributed import Client

        security = None if self.certificates is None else dask_tls.security(self.certificates)
        with Client(self.address, timeout=60, security=security) as client:
            client.wait_for_workers(workers, timeout=60)
        return self

    def stop(self) -> None:
        for process in self.processes.values():
            stop(process)


@pytest.fixture()
def cluster(tmp_path, monkeypatch):
    running = LocalCluster(tmp_path).start(workers=2)
    monkeypatch.setenv(compute.SCHEDULER_ENV, running.address)
    yield running
    running.stop()
    assert all(process.poll() is not None for process in running.processes.values())


def assert_same_episodes(directory: Path, expected: Path) -> None:
    for k in KS:
        got, want = (storage.read_episode(storage.episode_path(d, k)) for d in (directory, expected))
        for field in EPISODE_FIELDS:
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=f"k={k:g} {field}")
        for n in want.ec:
            np.testing.assert_array_equal(got.ec[n], want.ec[n])


@pytest.fixture(scope="module")
def local_episodes(tmp_path_factory):
    """The reference: the same textiles in local processes, no cluster configured."""
    directory = tmp_path_factory.mktemp("local")
    environment = os.environ.pop(compute.SCHEDULER_ENV, None)
    try:
        run = simulate_all(KS, TINY, directory, workers=2)
    finally:
        if environment is not None:
            os.environ[compute.SCHEDULER_ENV] = environment
    assert not run.failures
    return directory


def test_textiles_run_on_the_cluster_and_give_bit_identical_episodes(cluster, local_episodes, tmp_path, capsys):
    run = simulate_all(KS, TINY, tmp_path / "episodes", workers=2)
    assert not run.failures and sorted(run.episodes) == KS
    assert f"on Dask scheduler {cluster.address} (2 workers)" in capsys.readouterr().out
    assert_same_episodes(tmp_path / "episodes", local_episodes)
    again = simulate_all(KS, TINY, tmp_path / "episodes", workers=2)  # reuse works as locally
    assert sorted(again.reused) == KS


def test_a_worker_killed_mid_textile_loses_only_that_textile(cluster, local_episodes, tmp_path):
    from distributed import Client

    outcome = {}
    worker = threading.Thread(target=lambda: outcome.update(run=simulate_all(KS, TINY, tmp_path / "episodes", 2)))
    worker.start()
    victim = cluster.processes["worker0"]
    with Client(cluster.address) as client:
        deadline = time.monotonic() + 60
        while True:
            busy = {info["name"]: len(client.processing().get(address, ()))
                    for address, info in client.scheduler_info()["workers"].items()}
            if busy.get("worker0"):
                break
            assert time.monotonic() < deadline, "worker0 never got a textile"
            time.sleep(0.05)
        time.sleep(0.5)  # inside the textile, a few seconds long
        os.killpg(victim.pid, signal.SIGKILL)
    worker.join(timeout=300)
    assert not worker.is_alive() and victim.poll() is not None
    run = outcome["run"]
    assert not run.failures and sorted(run.episodes) == KS
    assert_same_episodes(tmp_path / "episodes", local_episodes)
    assert not list((tmp_path / "episodes").glob("*.tmp*"))


def test_workers_running_other_code_are_refused(cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(compute, "code_digest", lambda package_dir=None: "not-the-workers")
    with pytest.raises(ComputeError, match="run other elastic_context code"):
        simulate_all(KS[:1], TINY, tmp_path / "episodes", workers=1)
    assert not list((tmp_path / "episodes").glob("*.h5"))


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path, monkeypatch):
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    monkeypatch.setenv(compute.SCHEDULER_ENV, address)
    monkeypatch.setattr(compute, "CONNECT_TIMEOUT_S", 2)
    with pytest.raises(ComputeError, match=f"ELASTIC_CONTEXT_SCHEDULER={address}: no Dask scheduler reachable"):
        simulate_all(KS[:1], TINY, tmp_path / "episodes", workers=1)


@pytest.fixture()
def tls_cluster(tmp_path, monkeypatch):
    certificates = tmp_path / "certs"
    dask_tls.write_certificates(certificates)
    running = LocalCluster(tmp_path, certificates).start(workers=2)
    monkeypatch.setenv(compute.SCHEDULER_ENV, running.address)
    monkeypatch.setenv(dask_tls.TLS_DIR_ENV, str(certificates))
    yield running
    running.stop()


def test_over_mutual_tls_textiles_run_bit_identically_and_other_clients_are_refused(tls_cluster, local_episodes,
                                                                                   tmp_path, capsys):
    from distributed import Client

    run = simulate_all(KS, TINY, tmp_path / "episodes", workers=1)
    assert not run.failures and f"on Dask scheduler {tls_cluster.address} (2 workers)" in capsys.readouterr().out
    assert_same_episodes(tmp_path / "episodes", local_episodes)

    port = tls_cluster.address.rsplit(":", 1)[1]
    with pytest.raises((OSError, TimeoutError)):  # plain TCP to the TLS scheduler: no handshake, no client
        Client(f"tcp://127.0.0.1:{port}", timeout=5)
    stranger = tmp_path / "other-ca"
    dask_tls.write_certificates(stranger)  # a client whose certificate another CA signed
    with pytest.raises((OSError, TimeoutError)):
        Client(tls_cluster.address, timeout=5, security=dask_tls.security(stranger))
    from distributed.security import Security

    trusting = Security(tls_ca_file=str(tls_cluster.certificates / "ca.pem"), tls_client_cert=str(stranger / "client.pem"),
                        tls_client_key=str(stranger / "client-key.pem"), require_encryption=True)
    with pytest.raises((OSError, TimeoutError)):  # it trusts the scheduler, but the scheduler does not trust it
        Client(tls_cluster.address, timeout=5, security=trusting)
    with Client(tls_cluster.address, timeout=20, security=dask_tls.security(tls_cluster.certificates)) as client:
        assert len(client.scheduler_info()["workers"]) == 2  # the cluster still serves its own clients


def test_a_tls_scheduler_without_the_certificates_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv(compute.SCHEDULER_ENV, f"tls://127.0.0.1:{free_port()}")
    monkeypatch.delenv(dask_tls.TLS_DIR_ENV, raising=False)
    with pytest.raises(ComputeError, match="ELASTIC_CONTEXT_TLS_DIR: not set"):
        simulate_all(KS[:1], TINY, tmp_path / "episodes", workers=1)
    monkeypatch.setenv(dask_tls.TLS_DIR_ENV, str(tmp_path / "nothing"))
    with pytest.raises(ComputeError, match="missing .*ca.pem"):
        simulate_all(KS[:1], TINY, tmp_path / "episodes", workers=1)
    assert not list((tmp_path / "episodes").glob("*.h5"))



IMPORTED = "__import__('sys').modules.keys() >= {'elastic_context.sim.storage', 'h5py'}"  # eval'd in a worker


def test_a_local_pools_workers_start_with_its_imports_and_the_callers_environment_of_its_creation(monkeypatch):
    """Workers fork from one server per process, which imports the modules its first pool names;
    each pool's workers see the environment as the caller has it when the pool is made."""
    script = ("from elastic_context.cluster import compute\n"
              "with compute.local_pool(1, ('elastic_context.sim.storage',)) as pool:\n"
              f"    print(pool.submit(eval, {IMPORTED!r}).result())")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.stdout.strip() == "True", done.stderr[-2000:]  # a fresh interpreter has imported neither
    monkeypatch.setenv("ELASTIC_CONTEXT_POOL_PROBE", "first")
    with compute.local_pool(1, ()) as pool:
        assert pool.submit(os.getenv, "ELASTIC_CONTEXT_POOL_PROBE").result() == "first"
    monkeypatch.setenv("ELASTIC_CONTEXT_POOL_PROBE", "second")
    with compute.local_pool(2, ()) as pool:
        assert [pool.submit(os.getenv, "ELASTIC_CONTEXT_POOL_PROBE").result() for _ in range(2)] == ["second"] * 2
        assert pool.submit(os.getppid).result() != os.getpid()  # forked from the server, not from this process
