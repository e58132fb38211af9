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

import datetime
import ipaddress
import os
import socket
from pathlib import Path

from elastic_context.errors import ComputeError
from elastic_context.io import write_text_atomic

TLS_DIR_ENV = "ELASTIC_CONTEXT_TLS_DIR"
ROLES = ("scheduler", "worker", "client")
VALID_DAYS = 365


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _pem(key) -> str:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption()).decode()


def _certificate(subject: str, key, issuer_name, issuer_key, hosts: list[str], is_ca: bool):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    builder = (x509.CertificateBuilder().subject_name(name).issuer_name(issuer_name or name)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
               .add_extension(x509.BasicConstraints(ca=is_ca, path_length=None), critical=True))
    if not is_ca:
        names = []
        for host in hosts:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        # a worker both serves (the scheduler and peers connect to it) and connects: both usages
        builder = (builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
    return builder.sign(issuer_key or key, hashes.SHA256())


def write_certificates(directory: Path, hosts: list[str] | None = None) -> dict[str, Path]:
    """A new CA (`ca.pem`, `ca-key.pem`) and, signed by it, `<role>.pem` / `<role>-key.pem` for each
    of ROLES, valid for `hosts` (default: 127.0.0.1, localhost and this machine's name). Keys are
    readable by their owner only. Returns {file name: path}."""
    from cryptography.hazmat.primitives import serialization

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    hosts = list(dict.fromkeys(hosts or ["127.0.0.1", "localhost", socket.gethostname()]))
    ca_key = _key()
    ca = _certificate("elastic-context cluster CA", ca_key, None, None, hosts, is_ca=True)
    files = {"ca.pem": ca.public_bytes(serialization.Encoding.PEM).decode(), "ca-key.pem": _pem(ca_key)}
    for role in ROLES:
        key = _key()
        certificate = _certificate(f"elastic-context {role}", key, ca.subject, ca_key, hosts, is_ca=False)
        files[f"{role}.pem"] = certificate.public_bytes(serialization.Encoding.PEM).decode()
        files[f"{role}-key.pem"] = _pem(key)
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
