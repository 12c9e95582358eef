"""Rich progress on stderr for long steps; silent with ``--quiet`` or off a terminal."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

Update = Callable[[str, int, int], None]


@contextmanager
def progress_bar(quiet: bool, console: Console | None = None) -> Iterator[Update | None]:
    """Yield a ``(step, done, total)`` callback drawing one bar per step on stderr.

    A step's bar is completed when the next step starts (and when the block ends):
    callers report an item when they start it, so a finished step would otherwise
    stay at "reading logs 0/1" while the next one runs.
    """
    if quiet:
        yield None
        return
    console = console or Console(stderr=True)
    with Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(), console=console, transient=True,
    ) as bar:  # fmt: skip
        tasks: dict[str, int] = {}

        def finish_all() -> None:
            for task in bar.tasks:
                bar.update(task.id, completed=task.total)

        def update(step: str, done: int, total: int) -> None:
            if step not in tasks:
                finish_all()
                tasks[step] = bar.add_task(step, total=max(total, 1))
            bar.update(tasks[step], completed=done, total=max(total, 1))

        try:
            yield update
        finally:
            finish_all()


@contextmanager
def step(bar: Update | None, name: str) -> Iterator[None]:
    """One step without items of its own (an estimate, a report): 0/1 then 1/1."""
    if bar is not None:
        bar(name, 0, 1)
    yield
    if bar is not None:
        bar(name, 1, 1)
