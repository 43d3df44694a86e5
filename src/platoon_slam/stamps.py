"""Time stamps as integer nanoseconds since the Unix epoch, the form ROS messages carry them in
(``sec``, ``nanosec``). A float64 holds today's times to about 240 ns, so a stamp that goes
through seconds as a float comes out changed (…601.100000000 as …601.099999905): stamps stay
integers from the reader to the file written, and become float seconds only for arithmetic.
"""

from __future__ import annotations

from decimal import Decimal, InvalidOperation

import numpy as np

NS = 1_000_000_000


def from_msg(stamp) -> int:
    """A builtin_interfaces/Time (ROS 2) or time (ROS 1) as nanoseconds."""
    return int(stamp.sec) * NS + int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))


def from_text(text: str) -> int:
    """Decimal seconds written as text ("1767225601.1", "12.000345") as nanoseconds, exactly
    (to the nearest nanosecond beyond nine decimals); ValueError if it is not a number."""
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise ValueError(f"not a time stamp: {text!r}") from None
    if not value.is_finite():
        raise ValueError(f"not a time stamp: {text!r}")
    return int((value * NS).to_integral_value())


def from_seconds(seconds: float) -> int:
    """Float seconds as nanoseconds, for sources that only ever had floats."""
    return int(round(float(seconds) * NS))


def to_text(ns: int) -> str:
    """Nanoseconds as decimal seconds with all nine digits: "1767225601.100000000"."""
    ns = int(ns)
    sign, ns = ("-", -ns) if ns < 0 else ("", ns)
    return f"{sign}{ns // NS}.{ns % NS:09d}"


def seconds(ns) -> np.ndarray | float:
    """Nanoseconds (a number or an array) as float seconds, for arithmetic."""
    return np.asarray(ns, dtype=np.int64) * 1e-9 if np.ndim(ns) else int(ns) * 1e-9
