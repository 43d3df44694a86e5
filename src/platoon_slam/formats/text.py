"""Reading a text input file with errors that name it: a file that cannot be opened, or whose
bytes are not text (a binary file, a damaged copy), is the caller's error type, not a bare
OSError or UnicodeDecodeError."""

from __future__ import annotations

from pathlib import Path

from ..errors import PlatoonSlamError


def read_text(path: Path | str, what: str, error: type[PlatoonSlamError] = PlatoonSlamError) -> str:
    """The file's text (UTF-8, which ASCII files are too); ``what`` names the format in errors."""
    try:
        return Path(path).read_bytes().decode("utf-8")
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise error(f"{path}: not a {what} text file (byte {err.start} is not text)") from None
