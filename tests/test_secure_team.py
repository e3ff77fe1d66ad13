"""Secured teams: `rolecast team keys`, and strangers against a real `team up --secure`.

The keys are real files made by openssl and checked with ``openssl verify``. The team runs are
real processes over Zenoh on 127.0.0.1 and free ports (``tests.test_open_team``'s machinery):
sessions with no certificate, or one from another CA, try to join and replay the open team's
attacks; a session holding robot 2's certificate publishes on robot 1's and the world's keys,
and on its own (which must arrive: it shows the session was in the team). Every team is torn
down and every session closed in a finally; every wait is bounded.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rolecast.team.compose import resolved
from rolecast.team.keys import make_keys
from rolecast.team.launcher import Team, TeamOptions, endpoint
from tests.test_open_team import POSE, RTF, SEED, Stranger, attack, run_out, until
from tests.test_team import COMM, REQUEST, quiet
from wire.access import (
    CA_CERT,
    PASSWORDS,
    ROUTER,
    TEAM_FILE,
    WORLD,
    Auth,
    Credentials,
    KeysError,
    cert_file,
    key_file,
    load_credentials,
    password_file,
    robot_member,
)
from wire.body import Command, Observation
from wire.bus import cmd_key, event_key, obs_key, state_key
from wire.messages import SEQ_MAX, Event, State
from wire.team import REPORT_TRANSITION, RESULT, WORLD_ID, ready_key, result_key, trace_key
from wire.zenoh_bus import free_port

REPO = Path(__file__).resolve().parents[1]
OPENSSL = shutil.which("openssl")
needs_openssl = pytest.mark.skipif(OPENSSL is None, reason="the openssl command is not installed")
MEMBERS = [robot_member(1), robot_member(2), WORLD, ROUTER]
LOG = "team.log"  # the team's processes' output
# Counters a forged frame that reached a process would move (out_of_order and obs_stale can
# move in an unattacked run on a loaded machine).
FORGERY_COUNTERS = (
    *("bad_key", "spoofed", "seq_jump", "far_time", "early", "implausible"),
    *("results_revoked", "decode_errors", "malformed"),
)


def rolecast(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "rolecast.cli", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, cwd=REPO)


def openssl(*args: str) -> subprocess.CompletedProcess[str]:
    assert OPENSSL is not None
    return subprocess.run([OPENSSL, *args], capture_output=True, text=True, timeout=30)


def one_line_error(done: subprocess.CompletedProcess[str], code: int = 2) -> str:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == code, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    return lines[0]


# -- `rolecast team keys` -------------------------------------------------------------------


@needs_openssl
def test_team_keys_makes_a_ca_and_a_certificate_per_member_that_verify(tmp_path: Path) -> None:
    out = tmp_path / "keys"
    done = rolecast("team", "keys", str(COMM), "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert json.loads((out / TEAM_FILE).read_text()) == {"team": "commfail", "robots": [1, 2]}
    ca = out / CA_CERT
    for member in MEMBERS:
        cert, key = out / cert_file(member), out / key_file(member)
        assert key.stat().st_mode & 0o077 == 0, f"{key} is readable by others"
        verified = openssl("verify", "-CAfile", str(ca), str(cert))
        assert verified.returncode == 0 and verified.stdout.strip() == f"{cert}: OK", verified
        subject = openssl("x509", "-in", str(cert), "-noout", "-subject", "-nameopt", "RFC2253")
        assert subject.stdout.strip() == f"subject=CN={member}"
        public = openssl("x509", "-in", str(cert), "-noout", "-pubkey").stdout
        assert public and public == openssl("pkey", "-in", str(key), "-pubout").stdout, member
    passwords = dict(line.split(":", 1) for line in (out / PASSWORDS).read_text().splitlines())
    assert sorted(passwords) == sorted(MEMBERS) and len(set(passwords.values())) == len(MEMBERS)
    for member in MEMBERS:
        path = out / password_file(member)
        assert path.read_text().strip() == passwords[member] and len(passwords[member]) >= 32
        assert path.stat().st_mode & 0o077 == 0 and (out / PASSWORDS).stat().st_mode & 0o077 == 0
    # A certificate with the same name from another team's CA does not verify against this one.
    other = tmp_path / "other"
    make_keys(other, "commfail", [1, 2])
    forged = openssl("verify", "-CAfile", str(ca), str(other / cert_file(robot_member(1))))
    assert forged.returncode != 0
    again = one_line_error(rolecast("team", "keys", str(COMM), "--out", str(out)))
    assert "already holds" in again
    # A host needs the CA's certificate, team.json and its own pair only.
    host = tmp_path / "host"
    host.mkdir()
    for name in (CA_CERT, TEAM_FILE, cert_file(robot_member(1)), key_file(robot_member(1))):
        shutil.copy(out / name, host / name)
    assert load_credentials(host, robot_member(1)).cert == str((host / "robot-1.pem").resolve())
    with pytest.raises(KeysError, match=r"world\.pem is missing"):
        load_credentials(host, WORLD)


@needs_openssl
def test_a_missing_or_malformed_keys_directory_is_one_line_and_exit_2(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    make_keys(keys, "commfail", [1, 2])
    no_key = tmp_path / "no-key"
    shutil.copytree(keys, no_key)
    (no_key / key_file(robot_member(1))).unlink()
    bad_json = tmp_path / "bad-json"
    shutil.copytree(keys, bad_json)
    (bad_json / TEAM_FILE).write_text("{ not json")
    other_team = tmp_path / "other-team"
    make_keys(other_team, resolved(REQUEST, 1).team, [1, 2, 3, 4])
    robot = ["robot", "--id", "1", str(COMM), "--start-timeout", "1"]
    cases = {
        "is not a directory": [*robot, "--keys", str(tmp_path / "none")],
        "is missing": [*robot, "--keys", str(no_key)],
        "is not JSON": ["world", str(COMM), "--start-timeout", "1", "--keys", str(bad_json)],
        "but": ["world", str(COMM), "--start-timeout", "1", "--keys", str(other_team)],
        "holds no keys": [*robot[:2], "3", *robot[3:], "--keys", str(keys)],
        "is not a directory ": ["team", "up", str(COMM), "--keys", str(tmp_path / "none")],
        "is missing ": ["team", "up", str(COMM), "--keys", str(no_key)],
    }
    for expected, argv in cases.items():
        assert expected.strip() in one_line_error(rolecast(*argv)), argv
    router = rolecast("router", "--listen", "tcp/127.0.0.1:0", "--keys", str(bad_json))
    assert "is not JSON" in one_line_error(router)


def test_an_open_process_says_so_in_one_warning_line() -> None:
    world = ["world", str(COMM), "--listen", endpoint(free_port()), "--start-timeout", "0.5"]
    done = rolecast(*world)
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "open (unauthenticated)" in warnings[0], done.stderr


# -- strangers against a secured team -------------------------------------------------------


def forge_as_robot_2(s: Stranger, team: str) -> None:
    """Frames on robot 1's keys and the world's, which robot 2's certificate may not put."""
    now = s.t_s
    for _ in range(3):
        s.put(state_key(team, 1), State(1, SEQ_MAX, now, "Lead", term=99))
    lost = {"peer": 2, "reason": "token"}
    s.put(event_key(team, 1), Event(1, SEQ_MAX, now, 2, "peer_lost", data=lost))
    # The lead handed to robot 2 in robot 1's name (on an open team this makes two leaders).
    s.put(event_key(team, 1), Event(1, SEQ_MAX - 1, now, 2, "offer", term=99, rseq=1))
    s.put(event_key(team, 1), Event(1, SEQ_MAX, now, 2, "confirm", term=99, rseq=2))
    for robot in (1, 2):
        s.put(obs_key(team, robot), Observation(WORLD_ID, 1, 1e6, robot, POSE, POSE))
    for i in range(FLOOD):  # a flood of plausible observations, stamped now
        s.put(obs_key(team, 2), Observation(WORLD_ID, 10**6 + i, now, 2, POSE, POSE))
    s.put(cmd_key(team, 1), Command(1, 1, 1e6, (0.3, 0.0, 0.0)))
    end = {"end_reason": "completed", "t_s": now}
    s.put(result_key(team), Event(WORLD_ID, 1, now, -1, RESULT, data=end))
    s.put(result_key(team), Event(WORLD_ID, 2, 1e6, -1, RESULT, data=end))
    lead = {"source": "Follow", "target": "Lead", "kind": "exchange", "reason": "forged"}
    for i in range(3):
        s.put(trace_key(team, 1), Event(1, 10**6 + i, 1e5, 0, REPORT_TRANSITION, data=lead))
    s.token(ready_key(team, 1))


FLOOD = 50
FORGED_FRAMES = 3 + 1 + 2 + 2 + FLOOD + 1 + 2 + 3 + 1  # what forge_as_robot_2 puts, declares


def own_key_control(s: Stranger, team: str) -> None:
    """Robot 2's certificate may put on robot 2's keys: three States robot 1 counts as jumps."""
    for _ in range(3):
        s.put(state_key(team, 2), State(2, SEQ_MAX, s.t_s, "Follow", term=0))


def no_certificate(keys: Path) -> dict[str, Any]:
    """TLS that trusts the team's CA but shows no certificate of its own."""
    return {"root_ca_certificate": str(keys / CA_CERT), "verify_name_on_connect": False}


def foreign_certificate(keys: Path) -> dict[str, Any]:
    """TLS with robot 1's name on a certificate from another CA."""
    own = keys / cert_file(robot_member(1)), keys / key_file(robot_member(1))
    return {
        "root_ca_certificate": str(keys / CA_CERT),
        "connect_certificate": str(own[0]),
        "connect_private_key": str(own[1]),
        "verify_name_on_connect": False,
    }


def run_attacked(
    router: bool, tmp_path: Path, strike: Any, strangers: Any, auth: Auth = "tls"
) -> tuple[dict[str, Any], Stranger]:
    """A secured team run; `strangers(team)` joins sessions before the start, `strike(s, team)`
    is robot 2's session's once the lead has changed hands. The summary and that session."""
    sc = resolved(COMM, SEED)
    ids = sorted(r.id for r in sc.robots)
    opts = TeamOptions(
        COMM, rtf=RTF, seed=SEED, router=router, secure=True, auth=auth, log=tmp_path / LOG
    )
    team = Team(opts, ids, sc.duration_s_max, quiet)
    sessions: list[Stranger] = []
    try:
        team.start()
        assert team.keys is not None
        assert team.endpoint.startswith("tls/" if auth == "tls" else "tcp/")
        sessions += strangers(team, sc.team, tmp_path)
        own = load_credentials(team.keys, robot_member(2), auth)
        robot2 = Stranger(team.endpoint, credentials=own)
        sessions.append(robot2)
        robot2.watch(sc.team)
        s = robot2
        until(lambda: s.leader() is not None and s.t_s >= 8.0, 60, "leader", team)
        strike(robot2, sc.team)
        for other in sessions[:-1]:
            other.t_s = robot2.t_s
            attack(other, sc.team, 1, 2)
        summary = run_out(team)
    finally:
        for session in sessions:
            session.close()
        team.close()
    return summary, robot2


def outsiders(team: Team, name: str, tmp_path: Path) -> list[Stranger]:
    """A plain TCP session, a TLS one with no certificate and one from another CA, each
    claiming every robot ready before the start."""
    assert team.keys is not None
    foreign = tmp_path / "foreign"
    make_keys(foreign, name, [1, 2])
    plain = team.endpoint.replace("tls/", "tcp/", 1)
    found = [
        Stranger(plain),
        Stranger(team.endpoint, tls=no_certificate(team.keys)),
        Stranger(team.endpoint, tls=foreign_certificate(foreign)),
    ]
    for s in found:
        for robot in (1, 2):
            s.token(ready_key(name, robot))
        s.watch(name)
    return found


def password_outsiders(team: Team, name: str, tmp_path: Path) -> list[Stranger]:
    """A session with no password, and one with robot 1's name and a wrong password, each
    claiming every robot ready before the start."""
    wrong = Credentials(robot_member(1), name, None, auth="password", password="not-the-one")
    found = [Stranger(team.endpoint), Stranger(team.endpoint, credentials=wrong)]
    for s in found:
        for robot in (1, 2):
            s.token(ready_key(name, robot))
        s.watch(name)
    return found


def denied(summary: dict[str, Any]) -> int:
    """What access control dropped, by the summary: at the router (its own row), or in the
    world and the robots."""
    drops = summary["team"]["receive_drops"]
    rows = [counts for row, counts in drops.items() if row != "total"]
    return sum(int(row.get("acl_denied", 0)) for row in rows)


def log_of(tmp_path: Path) -> str:
    path = tmp_path / LOG
    return path.read_text(errors="replace") if path.exists() else ""


def forged(summary: dict[str, Any]) -> dict[str, dict[str, int]]:
    drops = summary["team"]["receive_drops"]
    return {
        row: {k: n for k, n in counts.items() if k in FORGERY_COUNTERS and n}
        for row, counts in drops.items()
        if row not in ("total", "router")
    }


@needs_openssl
@pytest.mark.timeout(150)
@pytest.mark.parametrize(
    ("router", "auth"),
    [(False, "tls"), (True, "tls"), (True, "password")],
    ids=["peers", "router", "router-password"],
)
def test_no_stranger_reaches_a_secured_team_and_robot_2_speaks_only_for_itself(
    router: bool, auth: Auth, tmp_path: Path
) -> None:
    def strike(s: Stranger, team: str) -> None:
        forge_as_robot_2(s, team)
        own_key_control(s, team)

    strangers = outsiders if auth == "tls" else password_outsiders
    summary, robot2 = run_attacked(router, tmp_path, strike, strangers, auth)
    seen = json.dumps({"end": summary["end_reason"], "forged": forged(summary)})
    assert summary["completed"] and summary["two_leaders"] == 0, seen
    # Only robot 2's own States arrived (at robot 1); nothing else any stranger sent did.
    assert forged(summary) == {"world": {}, "1": {"seq_jump": 3}, "2": {}}, seen
    assert robot2.states, "robot 2's session saw no State: it was not in the team"
    # What robot 2's session put on others' keys was dropped by access control, and counted
    # where it was dropped: at the router each of its frames and its token once; in the
    # mesh by every process it was sent to (those subscribed to its key).
    dropped, rows = denied(summary), summary["team"]["receive_drops"]
    if router:
        assert rows["router"] == {"acl_denied": FORGED_FRAMES}, json.dumps(rows)
        said = f"router: access control dropped {FORGED_FRAMES} messages in all"
        assert said in log_of(tmp_path), log_of(tmp_path)[-3000:]
    else:
        assert dropped > 0 and "router" not in rows, json.dumps(rows)


@needs_openssl
@pytest.mark.timeout(150)
def test_the_open_team_attacks_from_robot_2s_certificate_leave_one_leader(
    tmp_path: Path,
) -> None:
    leader: list[int] = []

    def strike(s: Stranger, team: str) -> None:
        lead = s.leader()
        assert lead is not None
        leader.append(lead)
        attack(s, team, lead, 2 if lead == 1 else 1)

    summary, _ = run_attacked(False, tmp_path, strike, lambda *_: [])
    rows = forged(summary)
    seen = json.dumps({"end": summary["end_reason"], "leader": leader, "forged": rows})
    assert summary["completed"] and summary["two_leaders"] == 0, seen
    # The forged results are the world's to publish: none reached a robot.
    assert "results_revoked" not in rows["1"] and "results_revoked" not in rows["2"], seen
    # A key whose id is not robot 2's is not robot 2's to put on: no robot sees the ² key.
    assert "bad_key" not in rows["1"] and "bad_key" not in rows["2"], seen


# -- keys kept outside the keys directory (--ca, --cert, --key) -----------------------------


def _apart(keys: Path, tmp_path: Path, member: str) -> tuple[Path, dict[str, Path]]:
    """A host directory with team.json only, and `member`'s TLS files kept in another."""
    host, secrets = tmp_path / "host", tmp_path / "secrets"
    host.mkdir(parents=True)
    secrets.mkdir(parents=True)
    shutil.copy(keys / TEAM_FILE, host / TEAM_FILE)
    files = {"ca": secrets / "ca.pem", "cert": secrets / "me.pem", "key": secrets / "me.key"}
    for name, source in (("ca", CA_CERT), ("cert", cert_file(member)), ("key", key_file(member))):
        shutil.copy(keys / source, files[name])
    return host, files


@needs_openssl
def test_a_members_tls_files_can_be_kept_apart_from_the_keys_directory(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    make_keys(keys, "commfail", [1, 2])
    host, files = _apart(keys, tmp_path, robot_member(1))
    held = load_credentials(host, robot_member(1), "tls", files)
    assert (held.ca_cert, held.cert, held.key) == tuple(str(files[n].resolve()) for n in files)
    with pytest.raises(KeysError, match=r"ca\.pem is missing"):  # a file not given: the dir's
        load_credentials(host, robot_member(1), "tls", {"cert": files["cert"]})
    with pytest.raises(KeysError, match=r"--cert: .* is not a file"):
        load_credentials(host, robot_member(1), "tls", {**files, "cert": tmp_path / "none"})
    with pytest.raises(KeysError, match="goes with --auth tls"):
        load_credentials(host, robot_member(1), "password", files)
    robot = ["robot", "--id", "1", str(COMM), "--start-timeout", "1"]
    apart = ["--ca", str(files["ca"]), "--cert", str(files["cert"]), "--key", str(files["key"])]
    missing = one_line_error(rolecast(*robot, "--keys", str(host), *apart[:4], "--key", "nope"))
    assert "--key: nope is not a file" in missing
    assert "needs --keys" in one_line_error(rolecast(*robot, *apart))
    router = rolecast("router", "--listen", "tcp/127.0.0.1:0", "--cert", str(files["cert"]))
    assert "needs --keys" in one_line_error(router)


@needs_openssl
@pytest.mark.timeout(120)
def test_a_member_with_its_tls_files_kept_apart_joins_a_secured_team(tmp_path: Path) -> None:
    """Robot 2's certificate and key, and the CA's, named one by one beside a directory that
    holds only team.json: a real TLS session on the team's endpoint hears the team lead; the
    same files from another team's CA hear nothing."""
    sc = resolved(COMM, SEED)
    team = Team(TeamOptions(COMM, rtf=RTF, seed=SEED, secure=True), [1, 2], 60.0, quiet)
    sessions: list[Stranger] = []
    try:
        team.start()
        assert team.keys is not None
        host, files = _apart(team.keys, tmp_path / "own", robot_member(2))
        foreign_keys = tmp_path / "foreign-keys"
        make_keys(foreign_keys, sc.team, [1, 2])
        _, foreign = _apart(foreign_keys, tmp_path / "foreign", robot_member(2))
        member = robot_member(2)
        own = Stranger(team.endpoint, credentials=load_credentials(host, member, "tls", files))
        stranger = Stranger(
            team.endpoint, credentials=load_credentials(host, member, "tls", foreign)
        )
        sessions += [own, stranger]
        for s in sessions:
            s.watch(sc.team)
        until(lambda: own.leader() is not None, 60, "a leader heard with the files apart", team)
        assert stranger.leader() is None and not stranger.states
    finally:
        for s in sessions:
            s.close()
        team.close()
