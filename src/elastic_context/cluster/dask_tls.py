"""Mutual TLS for the Dask cluster: one CA, and a certificate each for the scheduler, the workers and
the client (docs/cluster.md).

`write_certificates(DIR)` (`elastic-context cluster-certs DIR`) writes them into a directory outside
git. The scheduler and the workers start with `--tls-ca-file`, `--tls-cert` and `--tls-key`; the
pipeline connects to `ELASTIC_CONTEXT_SCHEDULER=tls://host:8786` with the client certificate from
`ELASTIC_CONTEXT_TLS_DIR` (`security`). Every side presents a certificate the CA signed and accepts
only peers whose certificate it signed, so a plain `tcp://` client and a client with another CA's
certificate are refused: only the holders of this CA's certificates can send the workers work.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from elastic_context.cluster.certificates import certificate, key_pem, new_key
from elastic_context.errors import ComputeError
from elastic_context.io import write_text_atomic

TLS_DIR_ENV = "ELASTIC_CONTEXT_TLS_DIR"
ROLES = ("scheduler", "worker", "client")


def write_certificates(directory: Path, hosts: list[str] | None = None) -> dict[str, Path]:
    """A new CA (`ca.pem`, `ca-key.pem`) and, signed by it, `<role>.pem` / `<role>-key.pem` for each
    of ROLES, valid for `hosts` (default: 127.0.0.1, localhost and this machine's name). Keys are
    readable by their owner only. Returns {file name: path}."""
    from cryptography.hazmat.primitives import serialization

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    hosts = list(dict.fromkeys(hosts or ["127.0.0.1", "localhost", socket.gethostname()]))
    ca_key = new_key()
    ca = certificate("elastic-context cluster CA", ca_key, None, None, hosts, is_ca=True)
    files = {"ca.pem": ca.public_bytes(serialization.Encoding.PEM).decode(), "ca-key.pem": key_pem(ca_key)}
    for role in ROLES:
        key = new_key()
        signed = certificate(f"elastic-context {role}", key, ca.subject, ca_key, hosts, is_ca=False)
        files[f"{role}.pem"] = signed.public_bytes(serialization.Encoding.PEM).decode()
        files[f"{role}-key.pem"] = key_pem(key)
    paths = {}
    for name, text in files.items():
        path = directory / name
        write_text_atomic(path, text)
        if name.endswith("-key.pem"):
            os.chmod(path, 0o600)
        paths[name] = path
    return paths


def security(directory: str | Path | None = None):
    """The client's `distributed.Security` for a `tls://` scheduler: this CA, the client certificate,
    encryption required; ComputeError naming what is missing."""
    from distributed.security import Security

    directory = directory or os.environ.get(TLS_DIR_ENV, "").strip()
    if not directory:
        raise ComputeError(f"{TLS_DIR_ENV}: not set; a tls:// scheduler needs the directory of the cluster's "
                           "certificates (elastic-context cluster-certs DIR)")
    files = {name: Path(directory) / name for name in ("ca.pem", "client.pem", "client-key.pem")}
    missing = [str(path) for path in files.values() if not path.is_file()]
    if missing:
        raise ComputeError(f"{TLS_DIR_ENV}={directory}: missing {', '.join(missing)} (elastic-context cluster-certs)")
    return Security(tls_ca_file=str(files["ca.pem"]), tls_client_cert=str(files["client.pem"]),
                    tls_client_key=str(files["client-key.pem"]), require_encryption=True)
