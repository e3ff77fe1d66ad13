"""A secured team: who its members are, what each may publish, and how a process proves it.

Theory of operation
-------------------
A secured team has a certificate authority of its own and one certificate per member, each
naming its member in the subject's common name: ``robot-<id>``, ``world``, ``router``. Every
link is TLS with mutual authentication (``transport/link/tls``, ``enable_mtls``): a process
that cannot show a certificate signed by the team's CA cannot open a link, so it cannot
publish, subscribe or declare anything. Zenoh's access control then decides, per link and per
message, what the member at the other end may do, matching its certificate's common name
(``cert_common_names``), default deny:

- robot ``<id>`` may put on ``rc/<team>/robot/<id>/**`` and ``rc/<team>/world/cmd/<id>``, and
  declare the liveliness tokens ``rc/<team>/alive/<id>`` and ``rc/<team>/ready/<id>``;
- the world may put on ``rc/<team>/world/obs/**``, ``rc/<team>/world/result`` and
  ``rc/<team>/world/scene``, and declare ``rc/<team>/alive/world``;
- every member may declare subscribers (data and liveliness) and liveliness queries anywhere
  under ``rc/<team>/**``: a member reads the whole team's traffic, as it does on an open team;
- the router is a relay: what it forwards was checked when it entered the router, so from the
  router a member takes anything under ``rc/<team>/**``;
- anything may leave towards a member (egress), under ``rc/<team>/**`` only.

*Where it is enforced.* Zenoh applies these rules in the node that receives a message, on the
link it arrives by. In the peer mesh (``team up``, or peers across hosts) no peer forwards for
another (Zenoh's peer-to-peer routing), so every frame reaches each process on a link from its
author and every process enforces the rules on its own ingress. With a router every process is
its client and holds one link only, to the router: the router enforces the rules on what its
clients send, and the clients trust what the router forwards (their own rules still refuse
anything outside the team's keys, or from a certificate that is not the router's).

*User and password* (``auth`` "password", the lighter alternative): no TLS; each process
proves its member name to the node it opens a link to with Zenoh's ``transport/auth/usrpwd``
(an HMAC of a nonce: the password does not cross the link), and the rules are matched on
``usernames``. Only the side that accepts a link learns who opened it, so this needs a router,
every other process its client: the router holds every member's password and the rules, a
client its own password only, and takes what the router forwards.

The same rules in every process (``access_control``), so no process needs another's
configuration. ``Credentials`` is what one process holds: the CA's certificate, its own
certificate and private key, and the rules. ``team.json`` in a keys directory names the team
and its robots, so a router, which has no scenario, builds the same rules.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast, get_args

WORLD = "world"
ROUTER = "router"
CA_CERT = "ca.pem"
CA_KEY = "ca.key"
TEAM_FILE = "team.json"
PASSWORDS = "passwords.txt"  # every member's password (Zenoh's dictionary_file): the router's
Auth = Literal["tls", "password"]
TEAM_NAME = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
# Everything a member's link may carry towards it, and what it may declare for reading.
_ALL = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]
_READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "reply"]


class KeysError(ValueError):
    """A keys directory that is missing, incomplete or not for this team: one line, exit 2."""


def robot_member(robot: int) -> str:
    """The member name (its certificate's common name) of robot `robot`."""
    return f"robot-{robot}"


def members(robots: Sequence[int]) -> list[str]:
    """Every member of a team with these robots: the robots, the world, the router."""
    return [*(robot_member(r) for r in sorted(robots)), WORLD, ROUTER]


def cert_file(member: str) -> str:
    """The file name of a member's certificate in a keys directory."""
    return f"{member}.pem"


def key_file(member: str) -> str:
    """The file name of a member's private key in a keys directory."""
    return f"{member}.key"


def password_file(member: str) -> str:
    """The file name of a member's password in a keys directory."""
    return f"{member}.password"


@dataclass(frozen=True, slots=True)
class Credentials:
    """What one process of a secured team holds: how it proves who it is, and the rules.

    ``auth`` "tls": the CA's certificate and its own certificate and key. ``auth``
    "password": its password and, where it accepts links (a router), every member's
    (``dictionary``: a Zenoh user-password file).
    """

    member: str
    team: str
    access_control: str | None  # the rules, as JSON (Zenoh's ``access_control`` section)
    auth: Auth = "tls"
    ca_cert: str = ""
    cert: str = ""
    key: str = ""
    password: str = ""
    dictionary: str = ""

    def tls(self) -> dict[str, Any]:
        """Zenoh's ``transport/link/tls`` section for this member."""
        return {
            "root_ca_certificate": self.ca_cert,
            "listen_certificate": self.cert,
            "listen_private_key": self.key,
            "connect_certificate": self.cert,
            "connect_private_key": self.key,
            "enable_mtls": True,
            # Members are told apart by their certificates' common names, not their host
            # names, which the keys were made without: the chain is still checked.
            "verify_name_on_connect": False,
        }

    def usrpwd(self) -> dict[str, Any]:
        """Zenoh's ``transport/auth/usrpwd`` section for this member."""
        return {  # Zenoh takes a user only with a password
            "user": self.member if self.password else None,
            "password": self.password or None,
            "dictionary_file": self.dictionary or None,
        }


def _rule(rule_id: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    }


def access_control(
    team: str, robots: Sequence[int], subject: str = "cert_common_names"
) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for a team (see the module docstring); members are
    matched by `subject`: their certificates' ``cert_common_names``, or ``usernames``."""
    root = f"rc/{team}"
    rules = [
        _rule("read", _READ, "ingress", [f"{root}/**"]),
        _rule("egress", _ALL, "egress", [f"{root}/**"]),
        _rule("relay", _ALL, "ingress", [f"{root}/**"]),
        _rule("world-put", ["put"], "ingress", [f"{root}/world/obs/**", f"{root}/world/result",
                                                 f"{root}/world/scene"]),
        _rule("world-token", ["liveliness_token"], "ingress", [f"{root}/alive/{WORLD}"]),
    ]  # fmt: skip
    subjects = [{"id": m, subject: [m]} for m in members(robots)]
    policies = [
        {"rules": ["read", "egress", "world-put", "world-token"], "subjects": [WORLD]},
        {"rules": ["read", "egress", "relay"], "subjects": [ROUTER]},
    ]
    for robot in sorted(robots):
        name = robot_member(robot)
        rules.append(_rule(f"{name}-put", ["put"], "ingress",
                           [f"{root}/robot/{robot}/**", f"{root}/world/cmd/{robot}"]))  # fmt: skip
        tokens = [f"{root}/alive/{robot}", f"{root}/alive/{robot}/*", f"{root}/ready/{robot}"]
        rules.append(_rule(f"{name}-token", ["liveliness_token"], "ingress", tokens))
        policies.append(
            {"rules": ["read", "egress", f"{name}-put", f"{name}-token"], "subjects": [name]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def team_record(team: str, robots: Sequence[int]) -> dict[str, Any]:
    """What ``team.json`` holds."""
    return {"team": team, "robots": sorted(robots)}


def read_team(directory: Path) -> tuple[str, list[int]]:
    """(team, robot ids) from a keys directory's ``team.json``; KeysError if it is not right."""
    path = directory / TEAM_FILE
    if not directory.is_dir():
        raise KeysError(f"--keys: {directory} is not a directory (make one: rolecast team keys)")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise KeysError(f"--keys: cannot read {path}: {exc.strerror}") from None
    except ValueError:
        raise KeysError(f"--keys: {path} is not JSON") from None
    team = record.get("team") if isinstance(record, dict) else None
    robots = record.get("robots") if isinstance(record, dict) else None
    good_ids = isinstance(robots, list) and all(type(r) is int and r >= 1 for r in robots)
    if type(team) is not str or not TEAM_NAME.match(team) or not good_ids or not robots:
        raise KeysError(f"--keys: {path} does not name a team and its robots")
    return team, list(robots)


def check_team(credentials: Credentials, team: str, source: object) -> None:
    """KeysError unless the credentials are for `team` (the team of scenario `source`)."""
    if credentials.team != team:
        held = f"the keys of team {credentials.team!r}"
        raise KeysError(f"--keys: {held}, but {source} is team {team!r}")


def auth_kind(text: str) -> Auth:
    """`text` as an Auth (KeysError, one line, if it is neither "tls" nor "password")."""
    for kind in get_args(Auth):
        if text == kind:
            return cast(Auth, kind)
    raise KeysError(f"--auth: {text!r} is not one of tls, password")


TLS_FILES = ("ca", "cert", "key")  # what `load_credentials`'s `files` may name elsewhere


def load_credentials(
    directory: Path, member: str, auth: str = "tls", files: Mapping[str, Path] | None = None
) -> Credentials:
    """The credentials of `member` in a keys directory, for `auth` "tls" or "password"
    (KeysError, one line, if something is missing or the directory holds no keys for
    `member`). `files` may name the team CA's certificate ("ca"), the member's certificate
    ("cert") and key ("key") where they are kept instead (a secrets mount, say): the
    directory then needs only ``team.json`` and what `files` does not name."""
    kind = auth_kind(auth)
    keys_team, robots = read_team(directory)
    if member not in members(robots):
        raise KeysError(f"--keys: {directory} holds no keys for {member} (team {keys_team!r})")
    given = {name: path for name, path in (files or {}).items() if path is not None}
    if kind == "password":
        if given:
            raise KeysError(f"--{sorted(given)[0]}: goes with --auth tls, not password")
        return _password_credentials(directory, member, keys_team, robots)
    names = {"ca": CA_CERT, "cert": cert_file(member), "key": key_file(member)}
    for name, path in given.items():
        if not Path(path).is_file():
            raise KeysError(f"--{name}: {path} is not a file")
    ca, cert, key = (
        str(Path(given[name]).resolve()) if name in given else _files(directory, [names[name]])[0]
        for name in TLS_FILES
    )
    rules = json.dumps(access_control(keys_team, robots))
    return Credentials(member, keys_team, rules, ca_cert=ca, cert=cert, key=key)


def _password_credentials(
    directory: Path, member: str, team: str, robots: Sequence[int]
) -> Credentials:
    """A member's password; the router's also every member's, and the team's rules: the links
    are the clients', and only the side that accepts a link learns who opened it."""
    if member == ROUTER:
        (dictionary,) = _files(directory, [PASSWORDS])
        rules = json.dumps(access_control(team, robots, "usernames"))
        return Credentials(member, team, rules, auth="password", dictionary=dictionary)
    (path,) = _files(directory, [password_file(member)])
    try:
        password = Path(path).read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise KeysError(f"--keys: cannot read {path}: {exc}") from None
    if not password:
        raise KeysError(f"--keys: {path} is empty")
    return Credentials(member, team, None, auth="password", password=password)


def _files(directory: Path, names: list[str]) -> list[str]:
    """The absolute paths of files in `directory` (KeysError naming the first missing one)."""
    paths = [directory / name for name in names]
    for path in paths:
        if not path.is_file():
            raise KeysError(f"--keys: {path} is missing (rolecast team keys makes it)")
    return [str(p.resolve()) for p in paths]
