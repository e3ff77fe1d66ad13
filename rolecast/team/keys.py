"""`rolecast team keys`: a team's certificate authority and one certificate per member.

Everything cryptographic is done by the ``openssl`` command: an EC P-256 key for the CA and for
each member (PKCS#8 PEM, readable by this user only), a self-signed CA certificate, and per
member a certificate signed by the CA whose subject's common name is the member's name
(``wire.access``: ``robot-<id>``, ``world``, ``router``), which is what Zenoh's access control
matches. Member certificates serve both ends of a link (``serverAuth`` and ``clientAuth``): in
the peer mesh every process listens and connects. They also name ``localhost`` and 127.0.0.1,
for clients that check the name of the host they connect to (the team's own processes do not:
they check the chain and tell members apart by common name).

The directory also gets ``team.json`` (the team and its robots, from which every process builds
the same access rules) and, for Zenoh's user-password authentication (the lighter alternative:
no certificates, no encryption), a random password per member (``<member>.password``, from
Python's ``secrets``) and all of them in ``passwords.txt``, the router's dictionary. A host
needs ``ca.pem``, ``team.json`` and its own member's pair (or password file; the router's,
``passwords.txt``); ``ca.key`` signs more certificates and should stay where the keys were
made.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

from wire.access import (
    CA_CERT,
    CA_KEY,
    PASSWORDS,
    TEAM_FILE,
    cert_file,
    key_file,
    members,
    password_file,
    team_record,
)

DAYS = 3650
OPENSSL_TIMEOUT_S = 30.0
MEMBER_EXTENSIONS = """\
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=DNS:localhost,IP:127.0.0.1
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid
"""


class KeysFailure(RuntimeError):
    """openssl is missing or failed: one line, exit 1."""


def _openssl(*args: str) -> None:
    tool = shutil.which("openssl")
    if tool is None:
        raise KeysFailure("the openssl command is not installed (Debian: apt-get install openssl)")
    try:
        done = subprocess.run(
            [tool, *args], capture_output=True, text=True, timeout=OPENSSL_TIMEOUT_S, check=False
        )
    except subprocess.TimeoutExpired:
        raise KeysFailure(f"openssl {args[0]} did not finish in {OPENSSL_TIMEOUT_S:g} s") from None
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise KeysFailure(f"openssl {args[0]} failed: {last}")


def _private_key(path: Path) -> None:
    curve = "ec_paramgen_curve:P-256"
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", curve, "-out", str(path))
    path.chmod(0o600)


def _ca(out: Path, team: str) -> None:
    _private_key(out / CA_KEY)
    _openssl(
        "req", "-new", "-x509", "-key", str(out / CA_KEY), "-subj", f"/CN=rolecast {team} CA",
        "-days", str(DAYS), "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign", "-out", str(out / CA_CERT),
    )  # fmt: skip


def _member(out: Path, member: str, work: Path) -> None:
    key, csr = out / key_file(member), work / f"{member}.csr"
    _private_key(key)
    _openssl("req", "-new", "-key", str(key), "-subj", f"/CN={member}", "-out", str(csr))
    _openssl(
        "x509", "-req", "-in", str(csr), "-CA", str(out / CA_CERT), "-CAkey", str(out / CA_KEY),
        "-CAcreateserial", "-CAserial", str(work / "ca.srl"), "-days", str(DAYS),
        "-extfile", str(work / "member.cnf"), "-out", str(out / cert_file(member)),
    )  # fmt: skip


def make_keys(out: Path, team: str, robots: Sequence[int]) -> list[str]:
    """Write the CA, every member's key and certificate and ``team.json`` into `out` (created
    if need be); the members. KeysFailure if openssl fails, OSError if `out` is not writable."""
    out.mkdir(parents=True, exist_ok=True)
    names = members(robots)
    with tempfile.TemporaryDirectory(prefix="rolecast-keys-") as tmp:
        work = Path(tmp)
        (work / "member.cnf").write_text(MEMBER_EXTENSIONS, encoding="ascii")
        _ca(out, team)
        for member in names:
            _member(out, member, work)
    _passwords(out, names)
    record = json.dumps(team_record(team, robots), indent=1) + "\n"
    (out / TEAM_FILE).write_text(record, encoding="utf-8")
    return names


def _passwords(out: Path, names: list[str]) -> None:
    lines = []
    for member in names:
        password = secrets.token_urlsafe(24)  # letters, digits, - and _: never the ':'
        _private_text(out / password_file(member), password + "\n")
        lines.append(f"{member}:{password}\n")
    _private_text(out / PASSWORDS, "".join(lines))


def _private_text(path: Path, text: str) -> None:
    """Write text to a file only this user can read (from its creation on)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def check_writable(out: Path) -> str | None:
    """Why keys cannot be written to `out`, or None."""
    if out.exists() and not out.is_dir():
        return f"--out: {out} exists and is not a directory"
    if (out / CA_CERT).exists():
        return f"--out: {out} already holds a team's keys ({CA_CERT}); choose another directory"
    parent = out if out.exists() else out.parent
    if parent.exists() and not os.access(parent, os.W_OK):
        return f"--out: {parent} is not writable"
    return None
