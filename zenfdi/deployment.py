"""The access-control folder of a deployment, and how a process finds its credentials and TLS files.

``zenfdi acl SCENARIO --out DIR`` writes it for a deployment by hand or by compose; ``zenfdi run``
writes a private one per run (fresh passwords, removed at the end) unless given one::

    DIR/deployment.json        run id, scenario, team size, routers (hub first), TLS mode, hub id
    DIR/routers/<name>.json5   each router's Zenoh config (access control, usrpwd dictionary)
    DIR/users.txt              0600: the routers' usrpwd dictionary, one user:password per line
    DIR/credentials/<user>     0600: one process's user:password

A child spawned by ``zenfdi run`` gets its ``user:password`` in the environment variable
``ZENFDI_CREDENTIALS`` (``/proc/<pid>/environ`` is readable only by its user, like a 0600 file),
never on its command line, which ``ps`` shows to every user. A process started by hand reads its
file (``--credentials FILE``).

TLS files (``--tls DIR``) follow one layout too: ``DIR/ca.pem``, and ``DIR/<user>.pem`` with
``DIR/<user>.key`` for the process whose user that is (the certificate's common name is the user).
"""

from __future__ import annotations

import json
import logging
import os
import stat
from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zenfdi.access import (
    TLS_MODES,
    Mesh,
    dictionary,
    new_logins,
    new_zid,
    parse_login,
    router_config,
    users,
)
from zenfdi.bus.connection import Login, Tls
from zenfdi.errors import RunError
from zenfdi.scenario import Scenario
from zenfdi.wire.keys import Keys, check_run_id

log = logging.getLogger(__name__)

CREDENTIALS_ENV = "ZENFDI_CREDENTIALS"
DEPLOYMENT_FILE = "deployment.json"
USERS_FILE = "users.txt"


def write_private(path: Path, text: str) -> None:
    """Write ``text`` to a file only its owner can read (0600 whatever the umask)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "w") as handle:
        os.fchmod(handle.fileno(), 0o600)
        handle.write(text)


@dataclass(frozen=True)
class AclFolder:
    """The folder ``zenfdi acl`` writes: router configs, the dictionary, each process's credentials."""

    path: Path
    run: str
    scenario: str
    robots: int
    mesh: Mesh

    def router_config(self, name: str) -> Path:
        return self.path / "routers" / f"{self.mesh.check_router(name)}.json5"

    @property
    def users_file(self) -> Path:
        return self.path / USERS_FILE

    def credentials(self, user: str) -> Path:
        return self.path / "credentials" / user

    def login(self, user: str) -> Login:
        return read_login(self.credentials(user), user)

    def check_tls(self, tls: str | None) -> None:
        """A deployment with mutual TLS needs its routers' certificates."""
        if self.mesh.tls == "mutual" and tls is None:
            raise RunError(f"--tls: expected the certificates folder ({self.path} uses mutual TLS) but found none")

    def check_run(self, run: str) -> None:
        if run != self.run:
            raise RunError(f"run id: expected {self.run!r} (the run {self.path} was made for) but found {run!r}")


def write_acl(folder: Path, scenario: Scenario, run: str, mesh: Mesh) -> AclFolder:
    """Write a deployment's access-control folder, with fresh passwords (and a fresh hub id)."""
    keys = Keys(check_run_id(run))
    if folder.exists() and any(folder.iterdir()) and not (folder / DEPLOYMENT_FILE).exists():
        raise RunError(f"--out: expected an empty folder or one made by zenfdi acl but found other files in {folder}")
    if mesh.edges and mesh.tls == "none" and mesh.hub_zid is None:
        mesh = Mesh(mesh.routers, mesh.tls, new_zid())
    for stale in (*folder.glob("credentials/*"), *folder.glob("routers/*.json5")):  # of an earlier zenfdi acl
        stale.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    logins = new_logins(users(scenario, mesh))
    write_private(folder / USERS_FILE, dictionary(logins))
    for login in logins.values():
        write_private(folder / "credentials" / login.user, login.line() + "\n")
    (folder / "credentials").chmod(0o700)
    described = {
        "run": run,
        "scenario": scenario.name,
        "robots": scenario.robots.count,
        "routers": list(mesh.routers),
        "tls": mesh.tls,
        "hub_zid": mesh.hub_zid,
    }
    (folder / DEPLOYMENT_FILE).write_text(json.dumps(described, indent=2) + "\n")
    users_file = str((folder / USERS_FILE).resolve())
    for name in mesh.routers:
        config = router_config(scenario, keys, mesh, name, users_file)
        path = folder / "routers" / f"{name}.json5"
        path.parent.mkdir(exist_ok=True)
        path.write_text(_json5(config, f"router {name!r} of run {run!r} (scenario {scenario.name!r}), by zenfdi acl"))
    return read_acl(folder)


def _json5(config: dict[str, Any], what: str) -> str:
    header = (
        f"// Zenoh config of {what}.\n"
        "// zenfdi router --acl DIR loads it and points dictionary_file at DIR/users.txt.\n"
    )
    return header + json.dumps(config, indent=2) + "\n"


def read_acl(folder: Path) -> AclFolder:
    described_path = folder / DEPLOYMENT_FILE
    try:
        described = json.loads(described_path.read_text())
        mesh = Mesh(tuple(described["routers"]), described["tls"], described.get("hub_zid"))
        acl = AclFolder(
            folder, check_run_id(described["run"]), str(described["scenario"]), int(described["robots"]), mesh
        )
    except FileNotFoundError:
        raise RunError(f"--acl: expected a folder made by zenfdi acl (with {DEPLOYMENT_FILE}) in {folder}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise RunError(f"--acl: expected a valid {described_path} but reading it said: {exc}") from None
    if mesh.tls not in TLS_MODES:
        raise RunError(f"{described_path}: tls: expected one of {', '.join(TLS_MODES)} but found {mesh.tls!r}")
    return acl


def read_login(path: Path, user: str) -> Login:
    """The credentials file of ``user``; refused if it names someone else."""
    try:
        text = path.read_text()
        mode = path.stat().st_mode
    except OSError as exc:
        raise RunError(f"--credentials: expected a readable file of user {user} but found: {exc.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("%s can be read by other users than its owner (chmod 600 it)", path)
    return _check_user(parse_login(text, str(path)), user, str(path))


def _check_user(login: Login, user: str, where: str) -> Login:
    if login.user != user:
        raise RunError(f"{where}: expected the credentials of {user} but found those of {login.user}")
    return login


def login_for(user: str, path: str | None, environ: MutableMapping[str, str]) -> Login | None:
    """This process's credentials: the file given, else ``ZENFDI_CREDENTIALS`` (taken out of
    ``environ`` so that nothing this process starts inherits it), else none."""
    if path is not None:
        environ.pop(CREDENTIALS_ENV, None)
        return read_login(Path(path), user)
    value = environ.pop(CREDENTIALS_ENV, None)
    if value is None:
        return None
    return _check_user(parse_login(value, CREDENTIALS_ENV), user, CREDENTIALS_ENV)


def child_environment(environ: Mapping[str, str], login: Login | None) -> dict[str, str]:
    """A child's environment: ``environ`` with ``login`` handed over (and no one else's)."""
    out = {name: value for name, value in environ.items() if name != CREDENTIALS_ENV}
    if login is not None:
        out[CREDENTIALS_ENV] = login.line()
    return out


def tls_files(folder: str | None, user: str) -> Tls | None:
    """The TLS files of ``user`` in ``folder`` (``--tls DIR``): the CA, and its certificate if there is one."""
    if folder is None:
        return None
    base = Path(folder)
    ca = base / "ca.pem"
    if not ca.is_file():
        raise RunError(f"--tls: expected the CA certificate {ca} but found no such file")
    cert, key = base / f"{user}.pem", base / f"{user}.key"
    if cert.is_file() != key.is_file():
        raise RunError(f"--tls: expected both {cert.name} and {key.name} in {base} but found only one")
    return Tls(ca, cert, key) if cert.is_file() else Tls(ca)
