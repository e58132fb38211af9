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


@contextlib.contextmanager
def team_server(directory: Path):
    """(https url, admin password, the CA's certificate, the server's log) of `elastic-context
    team-server` on 127.0.0.1, what `make team-server` runs (basic-auth, SQLite, served artifacts,
    HTTPS with a certificate from a new project CA), its state in `directory`."""
    port, admin_password = free_port(), secrets.token_urlsafe(12)
    env = {k: v for k, v in os.environ.items() if k not in MLFLOW_CLIENT_ENV}
    env.update(MLFLOW_FLASK_SERVER_SECRET_KEY=secrets.token_hex(16), MLFLOW_AUTH_ADMIN_PASSWORD=admin_password)
    log = directory / "team-server.log"
    process = start([sys.executable, "-m", "elastic_context", "team-server", str(directory / "state"), "--host",
                     "127.0.0.1", "--port", str(port), "--workers", "1"], log, cwd=directory, env=env)
    url, ca = f"https://127.0.0.1:{port}", directory / "state" / "tls" / "ca.pem"
    try:
        wait_until_healthy(f"{url}/health", process, log, context=lambda: ssl.create_default_context(cafile=ca))
        yield url, admin_password, ca, log
    finally:
        stop(process)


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
