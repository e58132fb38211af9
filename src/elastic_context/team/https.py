"""HTTPS for the team's MLflow server: its certificate, signed by the project's own CA (docs/cluster.md).

The CA is the one `elastic-context cluster-certs` makes for the Dask cluster (cluster/dask_tls.py)
where the folder holds it, else a new one written there; both are built by cluster/certificates.py.
This lives apart from the cluster's TLS so that the server's certificate can change without
touching what the training stages import (the Dask client's TLS), which would retrain every run.
"""

from __future__ import annotations

import socket
from pathlib import Path

from elastic_context.cluster.certificates import certificate, key_pem, new_key
from elastic_context.io import write_text_atomic

SERVER_CERT, SERVER_KEY = "mlflow-server.pem", "mlflow-server-key.pem"


def write_server_certificate(directory: Path, hosts: list[str] | None = None) -> dict[str, Path]:
    """The team MLflow server's certificate (`mlflow-server.pem`, `mlflow-server-key.pem`) for
    `hosts` (default: 127.0.0.1, localhost and this machine's name), signed by the CA in
    `directory` (`ca.pem`, `ca-key.pem`: the cluster's, from `cluster-certs`), or by a new CA
    written there where it holds none; {file name: path} of what it wrote. Clients trust `ca.pem`
    (MLFLOW_TRACKING_SERVER_CERT_PATH)."""
    import os

    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    hosts = list(dict.fromkeys(hosts or ["127.0.0.1", "localhost", socket.gethostname()]))
    ca_path, ca_key_path = directory / "ca.pem", directory / "ca-key.pem"
    files = {}
    if ca_path.is_file() and ca_key_path.is_file():
        ca = x509.load_pem_x509certificate(ca_path.read_bytes())
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
    else:
        ca_key = new_key()
        ca = certificate("elastic-context CA", ca_key, None, None, hosts, is_ca=True)
        files = {"ca.pem": ca.public_bytes(serialization.Encoding.PEM).decode(), "ca-key.pem": key_pem(ca_key)}
    key = new_key()
    signed = certificate("elastic-context MLflow server", key, ca.subject, ca_key, hosts, is_ca=False)
    files[SERVER_CERT] = signed.public_bytes(serialization.Encoding.PEM).decode()
    files[SERVER_KEY] = key_pem(key)
    for name, text in files.items():
        write_text_atomic(directory / name, text)
    for key_file in (name for name in files if name.endswith("-key.pem")):
        os.chmod(directory / key_file, 0o600)  # the keys: their owner's only
    return {name: directory / name for name in files}
