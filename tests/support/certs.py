"""Certificates for the TLS tests, made locally with ``openssl``: a CA and one leaf per process.

The layout is the one ``--tls DIR`` reads: ``DIR/ca.pem`` and ``DIR/<user>.pem`` / ``DIR/<user>.key``
(PKCS#8, what Zenoh's TLS link wants), the certificate's common name being the user name. Router
certificates carry both EKUs (a router listens and connects) and the names it is reached by as SANs.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

DAYS = "2"


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def new_key(name: str) -> tuple[str, ...]:
    """``openssl req`` arguments for a new P-256 key, unencrypted, into ``<name>.key``."""
    return ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key")


def make_ca(folder: Path, name: str = "ca") -> None:
    folder.mkdir(parents=True, exist_ok=True)
    _openssl(
        "req",
        "-x509",
        *new_key(name),
        "-out",
        f"{name}.pem",
        "-days",
        DAYS,
        "-subj",
        f"/CN=zenfdi-test-{name}",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
        cwd=folder,
    )


def make_leaf(folder: Path, user: str, names: tuple[str, ...] = (), ca: str = "ca", router: bool = False) -> None:
    """``folder/<user>.pem`` signed by ``folder/<ca>``; ``names`` (host names or IPs) become SANs."""
    sans = ",".join(f"IP:{n}" if n.replace(".", "").isdigit() else f"DNS:{n}" for n in (user, *names))
    usage = "serverAuth,clientAuth" if router else "clientAuth"
    extensions = folder / f"{user}.ext"
    extensions.write_text(
        "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\n"
        f"extendedKeyUsage={usage}\nsubjectAltName={sans}\n"
    )
    _openssl(
        "req",
        *new_key(user),
        "-out",
        f"{user}.csr",
        "-subj",
        f"/CN={user}",
        cwd=folder,
    )
    _openssl(
        "x509",
        "-req",
        "-in",
        f"{user}.csr",
        "-CA",
        f"{ca}.pem",
        "-CAkey",
        f"{ca}.key",
        "-CAcreateserial",
        "-out",
        f"{user}.pem",
        "-days",
        DAYS,
        "-extfile",
        extensions.name,
        cwd=folder,
    )
    extensions.unlink()
    (folder / f"{user}.csr").unlink()
    (folder / f"{user}.key").chmod(0o600)


def make_team(folder: Path, users: list[str], routers: dict[str, tuple[str, ...]]) -> Path:
    """A CA, a client certificate per user and a router certificate per router (with its SANs)."""
    make_ca(folder)
    for user in users:
        make_leaf(folder, user)
    for router, names in routers.items():
        make_leaf(folder, router, ("localhost", "127.0.0.1", *names), router=True)
    return folder
