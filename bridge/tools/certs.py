"""A private CA and one TLS certificate per role, for zenoh's mTLS and its access control.

Made with the ``openssl`` command line (present on Debian and in the images; the ``cryptography``
package is not a dependency of this project). Each role's certificate has the role as its common name
(what an ACL subject matches with ``cert_common_names``) and ``localhost``, ``127.0.0.1`` plus any
``--host`` as subject alternative names (what the connecting side verifies). Keys are EC P-256,
written with mode 0600.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from bridge.errors import BridgeError

log = logging.getLogger(__name__)

_ROLE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_HOST = re.compile(r"^[A-Za-z0-9][A-Za-z0-9.:-]{0,252}$")
_IP = re.compile(r"^(\d{1,3}(\.\d{1,3}){3}|[0-9a-fA-F:]*:[0-9a-fA-F:]*)$")


class CertError(BridgeError):
    """openssl is missing or refused, or a role or host name is not usable."""


@dataclass(frozen=True)
class RoleFiles:
    role: str
    certificate: Path
    private_key: Path


@dataclass(frozen=True)
class CertSet:
    ca_certificate: Path
    roles: tuple[RoleFiles, ...]


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("openssl not found on PATH (apt-get install openssl)")
    done = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise CertError(f"openssl {args[0]} failed: {last}")


def _san(hosts: tuple[str, ...]) -> str:
    names = []
    for h in ("localhost", "127.0.0.1", *hosts):
        entry = f"IP:{h}" if _IP.match(h) else f"DNS:{h}"
        if entry not in names:
            names.append(entry)
    return ",".join(names)


def make_certs(
    out_dir: Path, roles: tuple[str, ...], hosts: tuple[str, ...] = (), days: int = 365
) -> CertSet:
    """``ca.pem`` (+ ``ca.key``) and ``<role>.pem`` + ``<role>.key`` for each role, in ``out_dir``."""
    if not roles:
        raise CertError("no role given (e.g. --roles drone,estimator,planner,robot)")
    for r in roles:
        if not _ROLE.match(r):
            raise CertError(f"role {r!r} is not a plain name (letters, digits, '_', '.', '-')")
    for h in hosts:
        if not _HOST.match(h):
            raise CertError(f"host {h!r} is not a host name or an IP address")
    if len(set(roles)) != len(roles):
        raise CertError(f"roles repeat: {list(roles)}")
    if days <= 0:
        raise CertError(f"days must be positive, got {days}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl(
        "req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", str(days),
        "-subj", "/CN=mua-nbv CA", "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=out,
    )  # fmt: skip
    files = []
    with tempfile.TemporaryDirectory(prefix="mua-certs-") as tmp:
        ext = Path(tmp) / "leaf.ext"
        ext.write_text(
            "basicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
            f"subjectAltName={_san(hosts)}\n"
        )
        for role in roles:
            csr = Path(tmp) / f"{role}.csr"
            _openssl("req", *ec, "-keyout", f"{role}.key", "-out", str(csr), "-subj", f"/CN={role}", cwd=out)
            _openssl(
                "x509", "-req", "-in", str(csr), "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                "-out", f"{role}.pem", "-days", str(days), "-extfile", str(ext), cwd=out,
            )  # fmt: skip
            files.append(RoleFiles(role, out / f"{role}.pem", out / f"{role}.key"))
    for key in out.glob("*.key"):
        os.chmod(key, 0o600)
    (out / "ca.srl").unlink(missing_ok=True)
    log.info("wrote a CA and %d role certificates to %s", len(files), out)
    return CertSet(out / "ca.pem", tuple(files))
