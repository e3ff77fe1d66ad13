"""Bad input on the command line and in scenario files: one line naming the problem, exit 2,
no traceback. Every case fails before anything runs, so the file takes a few seconds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rolecast.cli.app import app

REPO = Path(__file__).resolve().parents[1]
COMM = str(REPO / "scenarios" / "manipulation" / "comm-failure.toml")
SEARCH = str(REPO / "scenarios" / "search" / "paper.toml")
PATROL = str(REPO / "scenarios" / "patrol" / "loop.toml")

OPTIONS = [
    (["sweep", "loss", COMM, "--rates", "nan"], "--rates"),
    (["sweep", "loss", COMM, "--rates", "2"], "--rates"),
    (["sweep", "loss", COMM, "--rates", "0:inf:0.1"], "--rates"),
    (["sweep", "tau", SEARCH, "--taus", "-1,0.2"], "--taus"),
    (["run", SEARCH, "--tau", "nan"], "--tau"),
    (["run", SEARCH, "--tau", "-1"], "--tau"),
    (["run", COMM, "--loss", "nan"], "--loss"),
    (["run", COMM, "--loss", "1.5"], "--loss"),
    (["run", "relay", "--loss-until", "nan"], "--loss-until"),
    (["team", "up", COMM, "--duration", "nan"], "--duration"),
    (["team", "up", COMM, "--timeout", "nan"], "--timeout"),
    (["team", "up", COMM, "--timeout", "-5"], "--timeout"),
    (["team", "up", COMM, "--rtf", "inf"], "--rtf"),
    (["team", "up", COMM, "--loss", "inf"], "--loss"),
    (["world", COMM, "--rtf", "nan"], "--rtf"),
    (["world", COMM, "--start-timeout", "inf"], "--start-timeout"),
    (["robot", "--id", "1", COMM, "--heartbeat-deadline", "nan"], "--heartbeat-deadline"),
    (["robot", "--id", "1", COMM, "--rtf", "0"], "--rtf"),
    (["chaos", "--minutes", "nan"], "--minutes"),
    (["chaos", "--loss-max", "nan"], "--loss-max"),
    (["chaos", "--pause-max", "nan"], "--pause-max"),
    (["chaos", "--pause-max", "0.1"], "--pause-max"),
    (["replay", COMM, "--loss", "nan"], "--loss"),
    (["plot", "timeline", COMM, "--loss", "-0.1"], "--loss"),
    (["bench", "world", "--seconds", "inf"], "--seconds"),
    (["bench", "search", "--tau", "nan"], "--tau"),
    (["run", "relay", "--robots", "1"], "--robots"),
    (["sweep", "loss", COMM, "--runs", "0"], "--runs"),
    (["team", "up", COMM, "--robots", "0"], "--robots"),
    (["team", "up", COMM, "--robot-nice", "20"], "--robot-nice"),
    (["bench", "world", "--repeat", "0"], "--repeat"),
]


def one_clean_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.mark.parametrize(("argv", "option"), OPTIONS, ids=[" ".join(a[:2]) for a, _ in OPTIONS])
def test_a_bad_number_names_its_option_in_one_line_and_exits_2(
    argv: list[str], option: str
) -> None:
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 2, (result.stdout, result.stderr, result.exception)
    line = one_clean_line(result.stderr)
    assert line.startswith(f"error: {option}: "), line


def scenario_with(tmp_path: Path, replace: str, by: str) -> Path:
    text = Path(COMM).read_text()
    assert replace in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(replace, by))
    return path


@pytest.mark.parametrize(
    ("replace", "by", "field"),
    [
        ('comm = "explicit"', 'comm = "telepathy"', "task.params.comm: must be one of"),
        ('comm = "explicit"', 'comm = "explicit"\nbogus_gain = 3', "task.params.bogus_gain:"),
        ('comm = "explicit"', 'comm = "explicit"\nspeed_mps = nan', "task.params.speed_mps:"),
    ],
)
@pytest.mark.parametrize("command", ["run", "scenario check"])
def test_a_bad_task_parameter_names_its_field_in_one_line_and_exits_2(
    tmp_path: Path, replace: str, by: str, field: str, command: str
) -> None:
    path = scenario_with(tmp_path, replace, by)
    result = CliRunner().invoke(app, [*command.split(), str(path)])
    assert result.exit_code == 2, (result.stdout, result.stderr)
    assert field in one_clean_line(result.stderr)


def test_a_patrol_parameter_must_be_finite(tmp_path: Path) -> None:
    path = tmp_path / "patrol.toml"
    path.write_text(Path(PATROL).read_text().replace("tau = 0.1", "tau = nan"))
    result = CliRunner().invoke(app, ["scenario", "check", str(path)])
    assert result.exit_code == 2 and "task.params.tau: must be a finite" in result.stderr


@pytest.mark.parametrize("command", [["run"], ["scenario", "check"]])
def test_a_scenario_nested_100000_deep_is_one_line_and_exit_2(
    tmp_path: Path, command: list[str]
) -> None:
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    # A real process: a RecursionError in a CliRunner would be caught by the runner itself.
    argv = [sys.executable, "-m", "rolecast.cli", *command, str(path)]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert one_clean_line(proc.stderr) == f"{path}: (top level): nested too deeply " + (
        "(arrays or tables within each other)"
    )


def test_a_figure_without_matplotlib_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """matplotlib is the `plot` extra (a robot or world image needs none): a figure command
    run without it says which extra to install, in one line."""
    code = (
        "import sys; sys.modules['matplotlib'] = None; sys.argv = ['rolecast', 'plot', "
        f"'timeline', {COMM!r}, '--out', {str(tmp_path / 't.png')!r}]; "
        "from rolecast.cli.app import main; main()"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        "error: figures need matplotlib: pip install 'rolecast[plot]' (scripts/setup.sh does)"
    ]
    assert not (tmp_path / "t.png").exists()
