"""The `rolecast` command line: one module per command group, `app` wires them together."""

from __future__ import annotations


def main() -> None:
    """Entry point of the `rolecast` console script."""
    from rolecast.cli.app import main as run

    run()
