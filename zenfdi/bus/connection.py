"""The value types of a connection: who logs in (:class:`Login`) and with which TLS files
(:class:`Tls`). The transport takes them; access control (``zenfdi.access``) and the deployment
folder (``zenfdi.deployment``) make them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Login:
    """A usrpwd user and password; the password never shows in a repr or a log line."""

    user: str
    password: str = field(repr=False)

    def line(self) -> str:
        """``user:password``, the format of the router's dictionary and of a credentials file."""
        return f"{self.user}:{self.password}"


@dataclass(frozen=True)
class Tls:
    """TLS files of one process: the CA that signs every certificate of the deployment, and the
    process's own certificate and PKCS#8 key if it has them. A client that has a certificate presents
    it (mutual TLS); whether a router requires its clients' comes from its config (``zenfdi acl --tls
    mutual``)."""

    ca: Path
    cert: Path | None = None
    key: Path | None = None
