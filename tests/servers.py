"""Real servers that tests start on 127.0.0.1: a free port, waiting until one answers, stopping it."""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import socket
import ssl
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

# what an MLflow client reads from the environment: a server test's clients set their own
MLFLOW_CLIENT_ENV = ("MLFLOW_TRACKING_URI", "MLFLOW_TRACKING_USERNAME", "MLFLOW_TRACKING_PASSWORD",
                     "MLFLOW_TRACKING_TOKEN", "MLFLOW_TRACKING_SERVER_CERT_PATH")


def without_job_runners() -> dict[str, str]:
    """This environment for a plain `mlflow server` or `mlflow ui`, without MLflow's GenAI job runners
    (as the team server's command sets it: mlflow_server.SERVER_ENV): nine processes fewer a start."""
    from elastic_context.team.mlflow_server import SERVER_ENV

    return {**os.environ, **SERVER_ENV}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start(command: list[str], log: Path, **popen) -> subprocess.Popen:
    """`command` in its own process group (so `stop` ends its children too), output to `log`."""
    return subprocess.Popen(command, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True, **popen)


def wait_until_healthy(url: str, process: subprocess.Popen, log: Path, timeout_s: float = 90, context=None) -> None:
    """Until GET `url` answers 200 (over TLS trusting `context()`'s CAs where given); fails with the
    server's log if it exits or never answers."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2, context=context() if context else None) as response:
                if response.status == 200:
                    return
        except OSError:
            pass
        assert process.poll() is None, log.read_text()[-3000:]
        assert time.monotonic() < deadline, f"{url} never answered:\n{log.read_text()[-3000:]}"
        time.sleep(0.5)


class TeamServer:
    """`elastic-context team-server` on 127.0.0.1, what `make team-server` runs (basic-auth with its
    credential cache, SQLite files or the PostgreSQL database `database_uri`, served artifacts, HTTPS
    with a certificate from a new project CA), its state in `directory`; `restart()` stops it and
    starts the same command again, on the same port and store."""

    def __init__(self, directory: Path, database_uri: str | None = None, auth_cache_ttl_s: int | None = None,
                 workers: int | None = 1):
        self.directory, self.port, self.admin_password = directory, free_port(), secrets.token_urlsafe(12)
        self.env = {k: v for k, v in os.environ.items() if k not in MLFLOW_CLIENT_ENV}
        self.env.update(MLFLOW_FLASK_SERVER_SECRET_KEY=secrets.token_hex(16), MLFLOW_AUTH_ADMIN_PASSWORD=self.admin_password)
        self.command = [sys.executable, "-m", "elastic_context", "team-server", str(directory / "state"), "--host",
                        "127.0.0.1", "--port", str(self.port)] + (["--workers", str(workers)] if workers else [])
        self.command += ["--database", database_uri] if database_uri else []
        self.command += ["--auth-cache-ttl", str(auth_cache_ttl_s)] if auth_cache_ttl_s is not None else []
        self.url, self.ca = f"https://127.0.0.1:{self.port}", directory / "state" / "tls" / "ca.pem"
        self.log, self.starts, self.process = directory / "team-server.log", 0, None

    def start(self) -> None:
        self.starts += 1
        self.directory.mkdir(parents=True, exist_ok=True)
        log = self.log.with_name(f"team-server-{self.starts}.log") if self.starts > 1 else self.log
        self.process = start(self.command, log, cwd=self.directory, env=self.env)
        wait_until_healthy(f"{self.url}/health", self.process, log, context=lambda: ssl.create_default_context(cafile=self.ca))

    def stop(self) -> None:
        if self.process is not None:
            stop(self.process)

    def restart(self) -> None:
        self.stop()
        self.start()


@contextlib.contextmanager
def team_server(directory: Path, database_uri: str | None = None, auth_cache_ttl_s: int | None = None):
    """(https url, admin password, the CA's certificate, the server's log) of a started `TeamServer`."""
    server = TeamServer(directory, database_uri, auth_cache_ttl_s)
    server.start()
    try:
        yield server.url, server.admin_password, server.ca, server.log
    finally:
        server.stop()


STORES = ("sqlite", "postgresql")  # the team server's stores: its SQLite files, or a PostgreSQL database


@contextlib.contextmanager
def team_server_on(store: str, directory: Path, postgres: PostgresCluster | None = None,
                   auth_cache_ttl_s: int | None = None):
    """`team_server` on `store`: its SQLite files, or a new database of the `postgres` cluster."""
    database = postgres.new_database() if store == "postgresql" else None
    with team_server(directory, database, auth_cache_ttl_s) as started:
        yield started


def postgres_bin() -> Path:
    """Debian's PostgreSQL programs (apt-get install postgresql; .ci/run does it)."""
    versions = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"), key=lambda p: int(p.parent.parent.name))
    assert versions, "the PostgreSQL tests need Debian's server: apt-get install postgresql (.ci/run does)"
    return versions[-1].parent


# MLflow's tracking and basic-auth schemas and its Default experiment, as a team server's first start
# creates them (a server that serves artifacts roots the Default experiment at mlflow-artifacts:/)
MLFLOW_SCHEMAS = """
import sys
from mlflow.server.auth.sqlalchemy_store import SqlAlchemyStore as UserStore
from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore
SqlAlchemyStore(sys.argv[1], sys.argv[2])
UserStore().init_db(sys.argv[1])
"""


class PostgresCluster:
    """A running PostgreSQL cluster of Debian's server on 127.0.0.1 (`postgres_cluster`). Each
    `new_database()` is a database of its own, copied from a template that holds what a team server's
    first start migrates and no user: every team server on one creates its own admin, as on a new
    team's database, without waiting for MLflow's migrations each time."""

    TEMPLATE = "mlflow_schemas"

    def __init__(self, binaries: Path, port: int, password: str):
        self.binaries, self.port, self.password, self.databases = binaries, port, password, 0

    def uri(self, database: str) -> str:
        return f"postgresql://elastic:{self.password}@127.0.0.1:{self.port}/{database}"

    def createdb(self, *arguments: str) -> None:
        subprocess.run([str(self.binaries / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "elastic",
                        *arguments], check=True, capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PGPASSWORD": self.password})

    def migrate_template(self) -> None:
        self.createdb(self.TEMPLATE)
        done = subprocess.run([sys.executable, "-c", MLFLOW_SCHEMAS, self.uri(self.TEMPLATE), "mlflow-artifacts:/"],
                              capture_output=True, text=True, timeout=300, env=without_job_runners())
        assert done.returncode == 0, done.stderr[-3000:]

    def new_database(self) -> str:
        """The URI (with its password) of a new database holding MLflow's empty schemas."""
        self.databases += 1
        name = f"mlflow{self.databases}"
        self.createdb("-T", self.TEMPLATE, name)
        return self.uri(name)


@contextlib.contextmanager
def postgres_cluster():
    """A new `PostgresCluster`, listening on 127.0.0.1 only; stopped and removed afterwards. As root it
    runs as the `postgres` user (PostgreSQL refuses root), in a folder that user owns."""
    import pwd
    import shutil
    import tempfile

    binaries, port, password = postgres_bin(), free_port(), secrets.token_urlsafe(12)
    root = Path(tempfile.mkdtemp(prefix="elastic-context-pg-"))
    as_owner: list[str] = []
    if os.geteuid() == 0:
        owner = pwd.getpwnam("postgres")
        os.chown(root, owner.pw_uid, owner.pw_gid)
        as_owner = ["runuser", "-u", "postgres", "--"]
    (root / "password").write_text(password)
    os.chmod(root / "password", 0o644)
    data, log = root / "data", root / "server.log"

    def run(*command: str) -> None:
        subprocess.run([*as_owner, *command], check=True, capture_output=True, text=True, timeout=120)

    try:
        run(str(binaries / "initdb"), "-D", str(data), "-U", "elastic", "--auth=scram-sha-256",
            f"--pwfile={root / 'password'}", "--no-sync")
        run(str(binaries / "pg_ctl"), "-D", str(data), "-l", str(log), "-w", "-o",
            f"-p {port} -k {root} -c listen_addresses=127.0.0.1", "start")
        cluster = PostgresCluster(binaries, port, password)
        cluster.migrate_template()
        yield cluster
    finally:
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            run(str(binaries / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


def stop(process: subprocess.Popen, timeout_s: float = 20) -> None:
    """SIGTERM to the process group, SIGKILL if it has not ended within `timeout_s`."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


class InterruptingProxy:
    """A TCP proxy on 127.0.0.1 in front of `target_port` that calls `interrupt()` when the client
    sends the `after`-th request line matching `pattern`, and drops that request: a deterministic
    place to kill a client mid-transfer. `after = None` forwards everything."""

    def __init__(self, target_port: int, pattern: bytes, after: int | None = None):
        import re
        import threading

        self.target_port, self.pattern, self.after = target_port, re.compile(pattern), after
        self.seen, self.interrupt = 0, lambda: None
        self.lock = threading.Lock()
        self.server = socket.socket()
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(64)
        self.port = self.server.getsockname()[1]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        import threading

        while True:
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            threading.Thread(target=self._pump, args=(client, upstream, True), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, False), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket, from_client: bool) -> None:
        tail = b""
        try:
            while chunk := source.recv(65536):
                if from_client and self._counts(tail + chunk, len(tail)):
                    self.interrupt()
                    return
                tail = chunk[-256:]
                sink.sendall(chunk)
        except OSError:
            pass
        finally:
            for end in (source, sink):
                try:
                    end.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                end.close()

    def _counts(self, data: bytes, already_seen: int) -> bool:
        """Counts the new matches in `data` (beyond its first `already_seen` bytes); True when the
        `after`-th has arrived."""
        matches = [m for m in self.pattern.finditer(data) if m.end() > already_seen]
        with self.lock:
            for _ in matches:
                self.seen += 1
                if self.after is not None and self.seen >= self.after:
                    return True
        return False

    def close(self) -> None:
        self.server.close()
