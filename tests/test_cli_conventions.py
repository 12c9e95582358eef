"""CLI conventions (issue 15 item 13): flags shown as flags, exit codes in every
command's --help, --time wherever --map is, and progress bars that complete."""

from __future__ import annotations

from contextlib import contextmanager

import pytest
import typer
from typer.testing import CliRunner

import calib.cli.estimate as estimate_cli
from calib.cli.main import app
from calib.cli.progress import progress_bar
from tests.conftest import DATASETS

runner = CliRunner()


def _commands() -> list[list[str]]:
    """Every leaf command of ``calib`` (``measure backlash`` included)."""
    out: list[list[str]] = []

    def walk(cmd, path: list[str]) -> None:
        if hasattr(cmd, "commands"):  # a group (typer's own click)
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
        else:
            out.append(path)

    walk(typer.main.get_command(app), [])
    return out


COMMANDS = _commands()


def test_every_command_is_found():
    names = {" ".join(c) for c in COMMANDS}
    assert {"calibrate", "estimate", "recalibrate", "rollback", "fleet", "measure static"} <= names
    assert len(names) == 13


@pytest.mark.parametrize("cmd", COMMANDS, ids=[" ".join(c) for c in COMMANDS])
def test_help_shows_flags_as_flags_exit_codes_and_time_with_map(cmd):
    res = runner.invoke(app, [*cmd, "--help"], terminal_width=100)
    assert res.exit_code == 0, res.output
    assert "<bool>" not in res.output  # --json, not --json <bool>
    assert "Exit codes: 0 " in " ".join(res.output.split())
    assert "2 bad" in " ".join(res.output.split())  # 2 is always bad input/configuration
    if "--map" in res.output:
        assert "--time" in res.output


def test_a_step_bar_completes_when_the_next_step_starts():
    """'reading logs 0/1' stayed on screen while the estimate ran."""
    with progress_bar(False) as bar:
        bar("reading logs", 0, 1)
        bar("estimating", 0, 1)
        progress = bar.__closure__  # the Progress the callback draws on
        tasks = next(c.cell_contents for c in progress if hasattr(c.cell_contents, "tasks"))
        first, second = tasks.tasks
        assert (first.completed, first.total) == (1, 1)
        assert second.completed == 0
    assert second.completed == second.total  # the block's end completes the last step


def test_estimate_reports_its_steps(monkeypatch):
    seen: list[tuple[str, int, int]] = []

    @contextmanager
    def recorder(quiet: bool):
        yield lambda step, done, total: seen.append((step, done, total))

    monkeypatch.setattr(estimate_cli, "progress_bar", recorder)
    res = runner.invoke(app, ["estimate", str(DATASETS / "logs" / "worn-eq21.csv.gz")])
    assert res.exit_code == 0, res.output
    assert seen[0] == ("reading logs", 0, 1) and ("reading logs", 1, 1) in seen
    assert seen[-2:] == [("estimating (ls)", 0, 1), ("estimating (ls)", 1, 1)]
