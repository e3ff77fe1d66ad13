"""`wire.acl_count`: what Zenoh's access control drops is counted, and stdout is unchanged.

Real Zenoh sessions on 127.0.0.1 (a free port), in a child process of their own: the count
takes over that process's stdout.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
import zenoh
from wire import acl_count
from wire.zenoh_bus import free_port

deny = sys.argv[1] == "deny"
if deny:
    assert acl_count.start(zenoh.init_log_from_env_or)
print("before the session", flush=True)
port = free_port()
rules = {
    "enabled": True,
    "default_permission": "allow",
    "rules": [{"id": "r", "messages": ["put"], "flows": ["ingress"], "permission": "deny",
               "key_exprs": ["test/denied/**"]}],
    "subjects": [{"id": "s", "interfaces": ["lo"]}],
    "policies": [{"rules": ["r"], "subjects": ["s"]}],
}

def config(**keys):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    for key, value in keys.items():
        c.insert_json5(key.replace("__", "/"), json.dumps(value))
    return c

checked = config(listen__endpoints=[f"tcp/127.0.0.1:{port}"], access_control=rules)
sender = config(listen__endpoints=[], connect__endpoints=[f"tcp/127.0.0.1:{port}"])
got = []
with zenoh.open(checked) as s1:
    sub = s1.declare_subscriber("test/**", lambda sample: got.append(str(sample.key_expr)))
    with zenoh.open(sender) as s2:
        deadline = time.monotonic() + 30
        while "test/allowed/probe" not in got and time.monotonic() < deadline:
            s2.put("test/allowed/probe", b"1")  # until the link is up and routes
            time.sleep(0.1)
        time.sleep(0.3)
        for i in range(5):
            s2.put("test/denied/x", b"1")
            s2.put("test/allowed/x", b"1")
            print(f"line {i}", end="\n" if i % 2 else "", flush=True)
        deadline = time.monotonic() + 10
        while got.count("test/allowed/x") < 5 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # anything else on its way has arrived
print()
got = [key for key in got if key != "test/allowed/probe"]
print(json.dumps({"got": got, "denied": acl_count.denied()}), flush=True)
"""


def run_child(mode: str) -> tuple[list[str], dict[str, object]]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    return lines, json.loads(lines[-1])


def test_each_denied_message_is_counted_and_stdout_passes_unchanged() -> None:
    lines, result = run_child("deny")
    assert result["got"] == ["test/allowed/x"] * 5  # the rule held
    assert result["denied"] == 5
    # The process's own output is there, in order, and none of Zenoh's log lines is.
    assert lines[:-1] == ["before the session", "line 0line 1", "line 2line 3", "line 4"]
    assert not any("intercepted" in line for line in lines)


def test_without_the_count_nothing_is_counted() -> None:
    _, result = run_child("open")
    assert result["denied"] == 0
