"""The `platoon-slam` command: thin adapters over library functions, one module per group of
commands; app.py is the frame they share (consoles, progress, errors and exit codes). Heavy
modules are imported inside the commands so that `--help` is instant."""

from . import experiments, inspection, mapping, simulation  # noqa: F401  (they register the commands)
from .app import app


def main() -> None:
    app()


__all__ = ["app", "main"]
