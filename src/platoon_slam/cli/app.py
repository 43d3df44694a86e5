"""The command's frame: the Typer app, the two consoles, `--version`, `--quiet`, `--log-level`,
progress bars, results as tables or JSON, and the one place where errors become a line on
stderr and an exit code.

Results (tables, JSON with ``--json``, the files written) go to stdout; progress, logs and
errors to stderr, so ``platoon-slam map REC > out.txt`` keeps the bar on the terminal. Exit
codes: 0 done, 2 bad input (a usage error or a library error that names the file or key),
3 a job that stopped part-way but kept what it had, 1 an unexpected failure, 130 interrupted.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import sys
from enum import Enum
from typing import Callable, Optional

import typer
from rich.console import Console
from rich.progress import TaskID
from typer.core import TyperGroup

stdout = Console(soft_wrap=True)  # results
stderr = Console(stderr=True, soft_wrap=True)  # progress, logs, errors
log = logging.getLogger("platoon_slam.cli")


class Settings:
    """What the global options set for the command that runs."""

    quiet = False
    debug = False


settings = Settings()


class _Group(TyperGroup):
    """The root group: a usage error (unknown option, bad value) becomes one `error:` line naming
    the command to ask for help, like every other bad input, instead of a boxed panel."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        try:
            # click's main also takes standalone_mode positionally; it is only ever given by keyword
            rv = super().main(*args, standalone_mode=False, **kwargs)  # type: ignore[misc]
        except Exception as err:  # click's exceptions, vendored by typer: known by their interface
            if not (standalone_mode and hasattr(err, "format_message") and hasattr(err, "exit_code")):
                raise
            ctx = getattr(err, "ctx", None)
            if type(err).__name__ == "NoArgsIsHelpError" and ctx is not None:  # the bare command: its help
                stdout.print(ctx.get_help(), highlight=False, markup=False)
                sys.exit(0)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            stderr.print(f"[bold red]error:[/] {err.format_message()}{hint}", highlight=False)
            sys.exit(err.exit_code)
        if standalone_mode:
            sys.exit(rv if isinstance(rv, int) else 0)
        return rv


app = typer.Typer(
    cls=_Group,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Multi-robot platoon mapping of lava tubes: simulate, map, evaluate, inspect recordings.",
)
world_app = typer.Typer(no_args_is_help=True, help="Worlds: export their ground truth.")
config_app = typer.Typer(no_args_is_help=True, help="Configuration files.")
app.add_typer(world_app, name="world")
app.add_typer(config_app, name="config")


class LogLevel(str, Enum):
    debug = "debug"
    info = "info"
    warning = "warning"
    error = "error"


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        stdout.print(f"platoon-slam {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="No progress bars and no log lines but errors (results still go to stdout)."
    ),
    log_level: Optional[LogLevel] = typer.Option(
        None, "--log-level", help="Log lines on stderr from this level up (default: warning)."
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="The same as --log-level info."),
):
    level = log_level.value if log_level else ("info" if verbose else ("error" if quiet else "warning"))
    settings.quiet, settings.debug = quiet, level == "debug"
    logging.basicConfig(
        level=level.upper(), format="%(levelname)s %(name)s: %(message)s", handlers=[_ConsoleLog()], force=True
    )


class _ConsoleLog(logging.Handler):
    """Log lines on the stderr console, one line each, above any progress bar it draws."""

    def emit(self, record: logging.LogRecord) -> None:
        stderr.print(self.format(record), markup=False, highlight=False, soft_wrap=True)


def fail(message: str, code: int = 2) -> None:
    """End the command with ``error: message`` on stderr."""
    stderr.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(code)


def note(message: str) -> None:
    """A line for the person at the terminal (stderr), not part of the result; --quiet drops it."""
    if not settings.quiet:
        stderr.print(message, highlight=False)


def warn(message: str) -> None:
    """Something the user asked for did not happen, though the command did its work (shown even with --quiet)."""
    stderr.print(f"[bold yellow]warning:[/] {message}", highlight=False)


class Interrupted(Exception):
    """Ctrl-C, with what the command can say about what it kept."""


def errors(fn: Callable) -> Callable:
    """Library errors become ``error: ...`` and exit code 2; anything else is a bug, said in one
    line (the traceback with --log-level debug), exit code 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from ..errors import PlatoonSlamError

        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except PlatoonSlamError as err:
            fail(str(err))
        except Interrupted as err:
            fail(f"interrupted; {err}", 130)
        except KeyboardInterrupt:
            fail("interrupted; nothing was written", 130)
        except OSError as err:  # a file the command had to read or write
            where = f"{err.filename}: " if err.filename else ""
            fail(f"{where}{err.strerror or err}")
        except Exception as err:
            log.debug("unexpected failure", exc_info=True)
            fail(
                f"unexpected failure ({type(err).__name__}: {err}); run again with --log-level debug for the "
                "traceback, and please report it",
                1,
            )

    return wrapper


def status(text: str):
    """A spinner on stderr while a step of unknown length runs (nothing with --quiet)."""
    return contextlib.nullcontext() if settings.quiet else stderr.status(text)


class PhaseBars:
    """A library ``Progress`` listener (platoon_slam.progress) drawn on stderr: one bar per phase,
    each with its own count and clock, so a finished phase never stands in for a running one."""

    def __init__(self, unit: str = ""):
        from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

        self.unit = unit
        self.bars = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[count]}"),
            TimeElapsedColumn(),
            TextColumn("{task.fields[detail]}"),
            console=stderr,
            disable=settings.quiet,
        )
        self.task: Optional[TaskID] = None
        self.phase: Optional[str] = None

    def __enter__(self) -> "PhaseBars":
        self.bars.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self.task is not None and exc[0] is None:
            self._finish()
        self.bars.__exit__(*exc)

    def __call__(self, phase: str, done: float, total: Optional[float], detail: str = "") -> None:
        if phase != self.phase:
            if self.task is not None:
                self._finish()
            self.task, self.phase = self.bars.add_task(phase, total=total, count="", detail=""), phase
        count = "" if total is None else f"{done:.0f}/{total:.0f}"
        assert self.task is not None
        self.bars.update(self.task, completed=done, total=total, count=count, detail=detail)

    def _finish(self) -> None:
        assert self.task is not None
        task = next(t for t in self.bars.tasks if t.id == self.task)
        if task.total is None:  # an open-ended phase: shown done, not pulsing
            self.bars.update(self.task, total=1, completed=1)
        else:  # done, though its last report came before its last piece of work ended
            self.bars.update(self.task, completed=task.total, count=f"{task.total:.0f}/{task.total:.0f}")
        self.bars.stop_task(self.task)


def emit(data: dict, as_json: bool, render: Callable[[], None]) -> None:
    """The command's result on stdout: as JSON, or as ``render`` prints it."""
    if as_json:
        typer.echo(json.dumps(data, indent=2, default=str))
    else:
        render()


JSON = typer.Option(False, "--json", help="Print the result as JSON on stdout.")
