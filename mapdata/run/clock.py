"""When this process started, so a console script's summary counts its start-up from there."""

from __future__ import annotations

import os
import time
from pathlib import Path


def process_started() -> float | None:
    """Wall-clock time (time.time()) this process started, to 10 ms (Linux /proc); None
    where /proc is not there. Start-up then counts the interpreter and the imports too."""
    try:
        stat = Path("/proc/self/stat").read_text()
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        started_ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, starttime
        age = uptime - started_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None
    return time.time() - max(age, 0.0)
