"""docs/validation.md's tables, generated from validation runs and stored beside the doc.

A marked region of the doc::

    <!-- validation-table:KEY:begin -->
    …
    <!-- validation-table:KEY:end -->

holds the table that :func:`region_text` makes from ``docs/data/validation_KEY.json``, the
essential numbers of one ``quadsim validate`` run (:func:`essentials`: per rung and policy
source the per-quadrotor post-fault RMS, how a flight stopped, a failed learning's reason, the
false detections, the saturation and the deviation; the run's command, date, machine and
commit).  ``quadsim validate SCENARIO --docs docs/validation.md`` flies (or, with ``--from``,
reads a ``validation.json``), stores that file and rewrites only its region, atomically
(:func:`write_docs`); :func:`check_docs` regenerates every region from its stored file, so a
hand edit that makes the doc disagree with the run it names fails the results test.
``KEY`` is ``SCENARIO_CONTROLLER`` (:func:`doc_key`).  ``python -m quadsim.experiments.validate_docs
--check FILE`` lists the regions that differ (exit 1), ``--write FILE`` remakes them all from
their stored runs (after a change of the table's format).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import re
import subprocess
from pathlib import Path
from typing import Any

from quadsim.atomic import write_json, write_text
from quadsim.experiments.common import stopped_text
from quadsim.scenario import ScenarioError

#: the stored file's format; :func:`load_run` tells it from a ``validation.json`` by this key
FORMAT = "quadsim-validation-doc/1"
MARKER = re.compile(r"^<!-- validation-table:(\S+):(begin|end) -->$")
#: the ``policy learned on`` cell per policy source (a controller that learns nothing: its own label)
LEARNED_ON = {"transfer": "paper", "relearned": "relearned"}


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


def short_reason(error: str) -> str:
    """A failed learning's reason without the scenario and field prefix nor the advice.

    ``"s: learning.attitude (quadrotor 1): the learned attitude policy of quadrotor 1 did not
    converge in 40 iterations; raise …"`` → ``"attitude policy of quadrotor 1 did not converge
    in 40 iterations"``.
    """
    head = error.split("; ", 1)[0]
    if "the learned " in head:
        return head.split("the learned ", 1)[1]
    return re.split(r": (?=[^:]*$)", head)[-1] if ": " in head else head


def _number(x: Any) -> float | None:
    """A JSON number, ``"inf"`` (:func:`quadsim.experiments.common.json_ready`) or null as a float or None."""
    if x is None:
        return None
    return float(x)


def essentials(report: dict[str, Any]) -> dict[str, Any]:
    """The numbers of a ``validate`` report the doc's table is made from (the stored file).

    Per flight: ``name``, ``source``, ``policy_learned_on``, ``rms_m`` (per quadrotor, post-fault
    RMS, else the final error; ``window`` says which), ``stopped`` (how a flight that stopped
    early stopped, else None), ``learning_failure`` (a failed learning's reason, else None),
    ``n_false_detections``, ``saturation_fraction``, ``deviation_m``.
    """
    rungs = []
    for e in report["rungs"]:
        m = e.get("metrics")
        row: dict[str, Any] = {"name": e["name"], "source": e["source"], "policy_learned_on": e["policy_learned_on"]}
        if m is None:
            row.update(rms_m=None, window=None, stopped=None, learning_failure=short_reason(e.get("learning_error") or "unknown"))
            row.update(n_false_detections=None, saturation_fraction=None, deviation_m=None)
        else:
            post = m["rms_error_post_fault_m"]
            values = post if post is not None else m["formation_error_final_m"]
            det = m.get("fault_detection") or {}
            row.update(
                rms_m=None if values is None else [_number(v) for v in values],
                window="post-fault" if post is not None else "final",
                stopped=stopped_text(m, "quadrotor") if m["diverged"] else None,
                learning_failure=None,
                n_false_detections=det.get("n_false_detections", 0),
                saturation_fraction=float(e["saturation_fraction"]),
                deviation_m=_number(e["deviation_from_reference_m"]),
            )
        rungs.append(row)
    tol = report["tolerances"]
    return {
        "format": FORMAT,
        "scenario": report["scenario"],
        "controller": report["controller"],
        "command": report.get("command") or f"quadsim validate {report['scenario']}",
        "provenance": report.get("provenance") or {"date": "unknown", "machine": "unknown", "commit": "unknown"},
        "tolerances": {k: tol[k] for k in ("max_rms_m", "max_deviation_m", "max_saturation")},
        "rungs": rungs,
    }


def load_run(path: str | Path) -> dict[str, Any]:
    """The essentials of a stored file or of a ``validation.json`` (``quadsim validate --out DIR``).

    Raises
    ------
    ScenarioError
        Naming ``--from``, for a file that is missing or neither kind.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ScenarioError(str(path), "--from", f"cannot read a validation report: {exc}") from None
    if isinstance(data, dict) and data.get("format") == FORMAT:
        return data
    if not (isinstance(data, dict) and {"scenario", "controller", "tolerances", "rungs"} <= data.keys()):
        raise ScenarioError(str(path), "--from", "not a validation.json of `quadsim validate` nor a stored docs/data file")
    return essentials(data)


def marker(key: str, edge: str) -> str:
    """The line that begins (``edge="begin"``) or ends (``"end"``) region ``key``."""
    return f"<!-- validation-table:{key}:{edge} -->"


def doc_key(run: dict[str, Any]) -> str:
    """The region's and the stored file's name: ``SCENARIO_CONTROLLER``."""
    return f"{run['scenario']}_{run['controller']}"


def data_path(docs: str | Path, key: str) -> Path:
    """Where the run of region ``key`` of ``docs`` is stored: ``data/validation_KEY.json`` beside the doc."""
    return Path(docs).parent / "data" / f"validation_{key}.json"


def rms_text(x: float | None) -> str:
    """A length to 2 significant digits: in mm below 0.1 m (``8.1 mm``, ``28 mm``), else in m (``0.90 m``)."""
    if x is None or math.isnan(x):
        return "—"
    if math.isinf(x):
        return "∞"
    value, unit = (1000 * x, "mm") if x < 0.1 else (x, "m")
    if value == 0:
        return f"0 {unit}"
    rounded = float(f"{value:.2g}")  # 2 significant digits; 9.96 → 10
    decimals = max(0, 1 - math.floor(math.log10(abs(rounded))))
    return f"{rounded:.{decimals}f} {unit}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'s' * (n != 1)}"


def row_cells(row: dict[str, Any], tol: dict[str, float]) -> list[str]:
    """``[rung, policy learned on, worst RMS, verdict, deviation from the paper rung]`` of one flight of the stored run.

    The verdict is the threshold's (holds or breaks), then the false detections and a saturation
    above the scenario's limit; the deviation is the RMS distance from the paper rung's trajectories.
    """
    learned_on = LEARNED_ON.get(row["source"], row["policy_learned_on"])
    if row["learning_failure"] is not None:
        where = " on the paper plant" if row["source"] == "transfer" else ""
        return [row["name"], learned_on, "—", f"learning fails{where}: {row['learning_failure']}", "—"]
    if row["stopped"] is not None:
        return [row["name"], learned_on, "—", f"breaks: {row['stopped']}", rms_text(row["deviation_m"])]
    worst = None if row["rms_m"] is None else max(row["rms_m"])
    words = ["holds" if worst is not None and worst <= tol["max_rms_m"] else "breaks"]
    if row["n_false_detections"]:
        words.append(_plural(row["n_false_detections"], "false detection"))
    if row["saturation_fraction"] > tol["max_saturation"]:
        words.append(f"rotors at their limits in {100 * row['saturation_fraction']:.1f} % of samples")
    cell = rms_text(worst) + (" (final error)" if row["window"] == "final" else "")
    deviation = "(reference)" if row["name"] == "paper" else rms_text(row["deviation_m"])
    return [row["name"], learned_on, cell, ", ".join(words), deviation]


def region_text(run: dict[str, Any], key: str) -> str:
    """The region's body: the table of the stored run, then the command, date, machine and commit."""
    tol = run["tolerances"]
    lines = ["| rung | policy learned on | worst post-fault RMS | verdict | deviation from the paper rung |", "|---|---|---|---|---|"]
    lines += ["| " + " | ".join(row_cells(r, tol)) + " |" for r in run["rungs"]]
    p = run["provenance"]
    lines += [
        "",
        f"A rung holds at a worst post-fault RMS ≤ {tol['max_rms_m']:g} m (the deviation's tolerance is "
        f"{rms_text(tol['max_deviation_m'])}). Run `{run['command']}` on {p['date']} ({p['machine']}; commit {p['commit']}), "
        f"stored beside this page in `data/validation_{key}.json`; this table is generated from it.",
    ]
    return "\n".join(lines)


def find_regions(text: str, where: str = "the doc") -> dict[str, tuple[int, int]]:
    """Every region of ``text``: key → (index of its first body line, index of its end marker), by line.

    Raises
    ------
    ScenarioError
        For a region not closed, an end marker without its start, a region inside another, or a key twice.
    """
    regions: dict[str, tuple[int, int]] = {}
    open_key, start = None, 0
    for i, line in enumerate(text.split("\n")):
        m = MARKER.match(line.strip())
        if not m:
            continue
        key, edge = m.group(1), m.group(2)
        if edge == "begin":
            if open_key is not None:
                raise ScenarioError(where, "--docs", f"line {i + 1}: region {key!r} begins inside region {open_key!r}")
            if key in regions:
                raise ScenarioError(where, "--docs", f"line {i + 1}: region {key!r} appears twice")
            open_key, start = key, i + 1
        else:
            if key != open_key:
                raise ScenarioError(where, "--docs", f"line {i + 1}: the end of region {key!r} without its begin")
            regions[key] = (start, i)
            open_key = None
    if open_key is not None:
        raise ScenarioError(where, "--docs", f"region {open_key!r} (line {start}) has no {marker(open_key, 'end')}")
    return regions


def require_region(docs: str | Path, key: str) -> None:
    """Check, before anything flies, that ``docs`` has the region ``key``.

    Raises
    ------
    ScenarioError
        Naming ``--docs``: no such file, malformed regions, or no region ``key`` (with the markers to add).
    """
    try:
        text = Path(docs).read_text()
    except OSError as exc:
        raise ScenarioError(str(docs), "--docs", f"cannot read: {exc}") from None
    if key not in find_regions(text, str(docs)):
        raise ScenarioError(
            str(docs),
            "--docs",
            f"no region for this run; add the lines {marker(key, 'begin')} and {marker(key, 'end')} where its table goes",
        )


def write_docs(docs: str | Path, run: dict[str, Any]) -> Path:
    """Store ``run`` beside ``docs`` and rewrite only its region, each file atomically; returns the stored file."""
    key = doc_key(run)
    require_region(docs, key)
    stored = data_path(docs, key)
    write_json(stored, run)
    run = load_run(stored)  # the table is made from the file as stored (a non-finite number is stored as null)
    text = Path(docs).read_text()
    start, end = find_regions(text, str(docs))[key]
    lines = text.split("\n")
    write_text(docs, "\n".join(lines[:start] + region_text(run, key).split("\n") + lines[end:]))
    return stored


def check_docs(docs: str | Path) -> list[str]:
    """What differs between each region of ``docs`` and what its stored run makes; empty when none does."""
    text = Path(docs).read_text()
    lines = text.split("\n")
    problems = []
    for key, (start, end) in find_regions(text, str(docs)).items():
        stored = data_path(docs, key)
        if not stored.is_file():
            problems.append(f"region {key!r}: its run {stored} is missing")
            continue
        if "\n".join(lines[start:end]) != region_text(load_run(stored), key):
            problems.append(f"region {key!r} differs from what {stored.name} makes (regenerate it: `--docs {docs} --from {stored}`)")
    return problems


def rewrite_docs(docs: str | Path) -> list[str]:
    """Remake every region of ``docs`` from its stored run, atomically; returns the keys remade."""
    keys = list(find_regions(Path(docs).read_text(), str(docs)))
    for key in keys:
        write_docs(docs, load_run(data_path(docs, key)))
    return keys


def main(argv: list[str] | None = None) -> int:
    """``python -m quadsim.experiments.validate_docs --check FILE | --write FILE``: exit 1 if a region differs."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m quadsim.experiments.validate_docs", description=__doc__.split("\n\n")[0])
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--check", metavar="FILE", help="list the regions that differ from their stored runs")
    what.add_argument("--write", metavar="FILE", help="remake every region from its stored run")
    args = ap.parse_args(argv)
    try:
        if args.write:
            print(f"{args.write}: remade {', '.join(rewrite_docs(args.write)) or 'no region'}")
            return 0
        problems = check_docs(args.check)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
