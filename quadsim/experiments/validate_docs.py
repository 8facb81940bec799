"""docs/validation.md's tables, generated from validation runs and stored beside the doc.

A marked region of the doc::

    <!-- generated: validate KEY -->
    …
    <!-- end generated -->

holds the table that :func:`region_text` makes from ``docs/data/validation_KEY.json``, the
essential numbers of one ``quadsim validate`` run (:func:`essentials`: per rung and policy
source the worst post-fault RMS, how a flight stopped, a failed learning's reason, the false
detections, the saturation and the deviation; and the run's date, machine and commit).
``quadsim validate SCENARIO --docs docs/validation.md`` flies (or, with ``--from``, reads a
``validation.json``), stores that file and rewrites only its region, atomically; the results
test checks each region equals what the generator makes from its stored file, so a hand edit
cannot make the doc disagree with the run it names.  ``KEY`` is ``SCENARIO_CONTROLLER``.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import re
import subprocess
from pathlib import Path
from typing import Any

from quadsim.experiments.common import largest, stop_word


def _cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, else :func:`platform.processor`, else the architecture."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _commit() -> str:
    """``git describe --always --dirty`` of the checkout the package runs from; ``unknown`` outside git."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=7"], cwd=here, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def provenance() -> dict[str, str]:
    """Where and when a run is made: ``{"date" (UTC, ISO), "machine", "commit"}``."""
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).date().isoformat(),
        "machine": f"{_cpu_model()}, {os.cpu_count()} cores, {platform.machine()}",
        "commit": _commit(),
    }
