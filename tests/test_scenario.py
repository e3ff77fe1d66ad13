"""Scenario files: loading, clear messages for bad files, resolving, the CLI's exit codes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rolecast.cli.app import app
from scenarios import (
    ScenarioError,
    dump_scenario,
    load_scenario,
    parse_scenario,
    resolve_scenario,
)
from scenarios.geometry import Circle, object_footprint, overlaps

ROOT = Path(__file__).resolve().parent.parent
BAD = sorted((ROOT / "tests" / "data" / "bad").glob("*.toml"))
GOOD = [ROOT / "scenarios" / "world-demo.toml", ROOT / "scenarios" / "bench-world.toml"]


def _expected(path: Path) -> list[str]:
    lines = path.read_text(encoding="utf-8").splitlines()
    return [
        line.removeprefix("# expect:").strip() for line in lines if line.startswith("# expect:")
    ]


def test_there_are_at_least_ten_kinds_of_bad_file() -> None:
    assert len(BAD) >= 10
    assert all(_expected(p) for p in BAD), "each bad file states the message it must produce"


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_file_gives_clear_messages_and_exit_code_2(path: Path) -> None:
    result = CliRunner().invoke(app, ["scenario", "check", str(path)])
    assert result.exit_code == 2, result.stdout
    assert isinstance(result.exception, SystemExit)  # a clean exit, not a crash
    lines = result.stderr.splitlines()
    for expected in _expected(path):
        assert any(expected in line for line in lines), (expected, lines)
    assert all(line.startswith(f"{path}: ") for line in lines)
    assert "Traceback" not in result.stderr and result.stdout == ""


def test_missing_file_is_one_clear_line() -> None:
    result = CliRunner().invoke(app, ["scenario", "show", "no/such/file.toml"])
    assert result.exit_code == 2
    assert result.stderr == "no/such/file.toml: no such file\n"


def test_many_problems_get_one_line_each() -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario(ROOT / "tests" / "data" / "bad" / "many_problems.toml")
    assert len(err.value.problems) == 4
    assert len(set(err.value.problems)) == 4


def test_real_process_exits_2_without_traceback() -> None:
    bad = ROOT / "tests" / "data" / "bad" / "negative_stiffness.toml"
    exe = Path(sys.executable).with_name("rolecast")
    proc = subprocess.run(
        [str(exe), "scenario", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stderr == f"{bad}: robots[2].arm.stiffness_npm: must be > 0\n"


@pytest.mark.parametrize("path", GOOD, ids=[p.stem for p in GOOD])
def test_good_files_check_and_show_round_trips(path: Path) -> None:
    result = CliRunner().invoke(app, ["scenario", "check", str(path)])
    assert result.exit_code == 0 and "ok" in result.stdout
    shown = CliRunner().invoke(app, ["scenario", "show", str(path), "--seed", "4"])
    assert shown.exit_code == 0
    resolved = resolve_scenario(load_scenario(path), 4)
    assert parse_scenario(shown.stdout) == resolved
    assert resolve_scenario(resolved, 99) == resolved  # resolving is idempotent
    assert dump_scenario(resolved) == shown.stdout


def test_random_placement_is_seeded_and_free_of_overlaps() -> None:
    sc = load_scenario(ROOT / "scenarios" / "bench-world.toml")
    a, b, c = resolve_scenario(sc, 1), resolve_scenario(sc, 1), resolve_scenario(sc, 2)
    assert a == b and a != c
    assert len(a.robots) == 20 and len(a.objects) == 30 and a.random is None
    assert {o.k for o in a.objects} <= {2, 3, 4, 5} and {o.v for o in a.objects} <= {1, 2, 3, 4, 5}
    shapes = [object_footprint(o) for o in a.objects]
    shapes += [Circle(r.pose[0], r.pose[1], 0.15) for r in a.robots]
    assert not any(overlaps(p, q) for i, p in enumerate(shapes) for q in shapes[:i])
    assert a.physics.traction_n_ref == 20.0


def test_task_section_is_free_form_for_task_code() -> None:
    text = """
        [arena]
        width_m = 5.0
        height_m = 5.0
        [task]
        kind = "search"
        params = { tau = 0.4, roles = ["explore", "attach"], nested = { x = 1 } }
    """
    sc = parse_scenario(text)
    assert sc.task is not None and sc.task.kind == "search"
    assert sc.task.params == {"tau": 0.4, "roles": ["explore", "attach"], "nested": {"x": 1}}
    assert parse_scenario(dump_scenario(sc)) == sc
