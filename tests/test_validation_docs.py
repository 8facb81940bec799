"""docs/validation.md's generated tables: each equals what its stored run makes, and the run reflies.

The regions ``<!-- validation-table:KEY:begin -->`` … ``:end`` of the doc are made by
:mod:`quadsim.experiments.validate_docs` from ``docs/data/validation_KEY.json``.  Checked here:
every region equals what its stored file makes (a hand edit fails); independently of the
generator, every RMS cell read back from the doc is the stored worst post-fault RMS to 2
significant digits and every verdict agrees with the threshold; the region editing touches
nothing outside its region; bad markers and bad ``--docs``/``--from`` use are clear errors
(exit 2, before anything flies).  The slow test reflies the cheap ``mujoco`` rung and finds
the stored numbers: the run is deterministic with the seed, so they agree to 1e-9 relative
(rounding of summation order only; in practice bit for bit).
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest

from quadsim.cli import main
from quadsim.experiments.validate_docs import (
    check_docs,
    data_path,
    essentials,
    find_regions,
    load_run,
    marker,
    region_text,
    rms_text,
    short_reason,
    write_docs,
)
from quadsim.scenario import ScenarioError

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "docs" / "validation.md"
#: the doc's tables and the runs they are made from
KEYS = ("realistic_triangle_realloc", "paper_triangle_realloc")


def _table_rows(key: str) -> list[list[str]]:
    """The cells of the table in region ``key`` of the doc, read as markdown (not with the generator)."""
    text = DOC.read_text()
    body = text.split(marker(key, "begin"), 1)[1].split(marker(key, "end"), 1)[0]
    rows = [line for line in body.splitlines() if line.startswith("| ")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[1:]]  # the header off (the rule does not start "| ")


def _metres(cell: str) -> float | None:
    m = re.fullmatch(r"([0-9.]+) (mm|m)", cell)
    return None if m is None else float(m.group(1)) * (1e-3 if m.group(2) == "mm" else 1.0)


# --- the doc against its stored runs ------------------------------------------------------


def test_every_region_of_the_doc_equals_what_its_stored_run_makes():
    assert set(KEYS) <= set(find_regions(DOC.read_text()))
    problems = check_docs(DOC)
    assert not problems, "\n".join(problems) + f"\nremake: python -m quadsim.experiments.validate_docs --write {DOC}"


@pytest.mark.parametrize("key", KEYS)
def test_the_tables_cells_are_the_stored_numbers(key):
    """Read back from the markdown: the RMS to 2 significant digits (half a unit of the second
    digit, relative ≤ 5 %), the verdict against the stored threshold, the false detections."""
    run = load_run(data_path(DOC, key))
    rows = _table_rows(key)
    assert len(rows) == len(run["rungs"])
    for cells, stored in zip(rows, run["rungs"]):
        assert cells[0] == stored["name"]
        if stored["learning_failure"] is not None:
            assert cells[2] == "—" and cells[3].startswith("learning fails")
            continue
        worst = max(stored["rms_m"])
        shown = _metres(cells[2])
        digit = 10 ** (math.floor(math.log10(shown)) - 1)  # the second significant digit's unit
        assert abs(shown - worst) <= 0.5 * digit * (1 + 1e-9), (cells, worst)
        assert cells[3].startswith("holds" if worst <= run["tolerances"]["max_rms_m"] else "breaks")
        n = stored["n_false_detections"]
        assert (f"{n} false detection" in cells[3]) == (n > 0)


def test_rms_text_keeps_two_significant_digits_in_the_unit_the_doc_uses():
    cases = [(0.0081, "8.1 mm"), (0.028, "28 mm"), (0.0996, "100 mm"), (0.1, "0.10 m"), (0.9, "0.90 m"), (1.74, "1.7 m"), (123.4, "120 m")]
    for x, text in cases:
        assert rms_text(x) == text
    for x in [3.1e-4, 0.0047, 0.0551, 0.0999, 0.42, 7.77, 55.5]:  # read back within half a unit of the 2nd digit
        shown = _metres(rms_text(x))
        assert abs(shown - x) <= 0.5 * 10 ** (math.floor(math.log10(shown)) - 1) * (1 + 1e-9)
    assert rms_text(None) == "—"


# --- the generator, on a synthetic report ------------------------------------------------


def _metrics(rms, n_false=0, diverged=False):
    return {
        "rms_error_post_fault_m": rms,
        "formation_error_final_m": rms,
        "diverged": diverged,
        "diverged_at_s": 3.2 if diverged else None,
        "diverged_quad": 2 if diverged else None,
        "divergence_reason": "tilt beyond 90°" if diverged else None,
        "stop_kind": "flipped" if diverged else None,
        "fault_detection": {"n_false_detections": n_false},
    }


def _report():
    tol = {"max_rms_m": 0.2, "max_deviation_m": 0.05, "max_saturation": 0.05}
    flight = {"plant": "mujoco", "effects": [], "saturation_fraction": 0.0, "deviation_from_reference_m": 0.01}
    return {
        "scenario": "s",
        "controller": "realloc",
        "tolerances": tol,
        "command": "quadsim validate s",
        "provenance": {"date": "2026-01-01", "machine": "m", "commit": "abc1234"},
        "rungs": [
            dict(flight, name="paper", source="transfer", policy_learned_on="paper", metrics=_metrics([0.004, 0.0081])),
            dict(flight, name="mujoco+x", source="transfer", policy_learned_on="paper", metrics=_metrics([0.9, 0.3], n_false=3)),
            dict(flight, name="mujoco+x", source="relearned", policy_learned_on="mujoco+x", metrics=_metrics(None, diverged=True)),
            dict(
                flight,
                name="mujoco+y",
                source="relearned",
                policy_learned_on="mujoco+y",
                metrics=None,
                learning_error="s_y: learning.attitude (quadrotor 1): the learned attitude policy of quadrotor 1 did not "
                "converge in 30 iterations; raise learning.max_iterations (2 more failed checks in the report)",
            ),
        ],
    }


def test_the_table_of_a_report():
    lines = region_text(essentials(_report()), "s_realloc").splitlines()
    rows = [line.split(" | ") for line in lines if line.startswith("| ")][1:]  # the header off
    assert rows[0][2:4] == ["8.1 mm", "holds"]
    assert rows[1][2:4] == ["0.90 m", "breaks, 3 false detections"]
    assert rows[2][2:4] == ["—", "breaks: flipped at 3.20 s (quadrotor 2: tilt beyond 90°)"]
    assert rows[3][2:4] == ["—", "learning fails: attitude policy of quadrotor 1 did not converge in 30 iterations"]


def test_short_reason_drops_the_prefix_and_the_advice():
    assert short_reason("s: learning (input map): matrix is singular; raise the exploration amplitudes") == "matrix is singular"


# --- editing the doc ---------------------------------------------------------------------


def _doc(tmp_path, *keys) -> Path:
    parts = ["# Title", "", "prose before"]
    for k in keys:
        parts += [marker(k, "begin"), "| old | table |", marker(k, "end"), f"prose after {k}"]
    path = tmp_path / "docs" / "validation.md"
    path.parent.mkdir()
    path.write_text("\n".join(parts) + "\n")
    return path


def test_write_docs_rewrites_only_its_region_and_stores_the_run(tmp_path):
    doc = _doc(tmp_path, "other_key", "s_realloc")
    before = doc.read_text()
    stored = write_docs(doc, essentials(_report()))
    assert stored == doc.parent / "data" / "validation_s_realloc.json"
    after = doc.read_text()
    region = after.split(marker("s_realloc", "begin") + "\n")[1].split("\n" + marker("s_realloc", "end"))[0]
    assert region == region_text(json.loads(stored.read_text()), "s_realloc")
    # outside the region, byte for byte the same
    assert after.replace(region, "| old | table |") == before
    write_docs(doc, essentials(_report()))
    assert doc.read_text() == after  # idempotent
    assert check_docs(doc) == ["region 'other_key': its run " + str(data_path(doc, "other_key")) + " is missing"]


def test_a_hand_edit_of_a_region_is_found(tmp_path):
    doc = _doc(tmp_path, "s_realloc")
    write_docs(doc, essentials(_report()))
    assert check_docs(doc) == []
    doc.write_text(doc.read_text().replace("0.90 m", "0.41 m"))
    (problem,) = check_docs(doc)
    assert "s_realloc" in problem and "differs" in problem


@pytest.mark.parametrize(
    "lines, what",
    [
        ([marker("a", "begin"), "x"], "has no"),
        ([marker("a", "end")], "without its begin"),
        ([marker("a", "begin"), marker("b", "begin"), marker("b", "end"), marker("a", "end")], "inside"),
        ([marker("a", "begin"), marker("a", "end"), marker("a", "begin"), marker("a", "end")], "twice"),
    ],
)
def test_bad_markers_are_clear_errors(lines, what):
    with pytest.raises(ScenarioError, match=what):
        find_regions("\n".join(lines))


def test_a_doc_without_the_region_is_refused_before_anything_flies(tmp_path, capsys):
    doc = _doc(tmp_path, "other_key")
    # no region for realistic_triangle_realloc: exit 2 at once (a flight would take minutes)
    assert main(["validate", "realistic_triangle", "--docs", str(doc), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert marker("realistic_triangle_realloc", "begin") in err
    assert not (doc.parent / "data").exists()


def test_from_a_run_of_another_scenario_or_without_docs_is_bad_input(tmp_path, capsys):
    doc = _doc(tmp_path, "paper_triangle_ftc")
    stored = data_path(DOC, "realistic_triangle_realloc")
    assert main(["validate", "paper_triangle", "--docs", str(doc), "--from", str(stored)]) == 2
    assert "is a run of realistic_triangle with realloc" in capsys.readouterr().err
    assert main(["validate", "realistic_triangle", "--from", str(stored)]) == 2
    assert "--docs" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{}")
    assert main(["validate", "paper_triangle", "--docs", str(doc), "--from", str(tmp_path / "bad.json")]) == 2


def test_from_a_stored_run_remakes_the_doc_s_region(tmp_path):
    doc = tmp_path / "docs" / "validation.md"
    doc.parent.mkdir()
    shutil.copy(DOC, doc)
    key = "realistic_triangle_realloc"
    text = doc.read_text()
    start, end = find_regions(text)[key]
    lines = text.split("\n")
    doc.write_text("\n".join(lines[:start] + lines[end:]))  # the region emptied
    assert main(["validate", "realistic_triangle", "--docs", str(doc), "--from", str(data_path(DOC, key))]) == 0
    assert doc.read_text() == text


# --- the stored run reflies --------------------------------------------------------------


@pytest.mark.slow
def test_the_mujoco_rung_reflies_to_the_stored_numbers(tmp_path):
    """One cheap rung of ``realistic_triangle`` (about 10 s with cached policies; learning them first
    takes a few minutes): same seed, same numbers, to 1e-9 relative.  A change that moves them (learning, controllers, physics) fails here:
    rerun ``quadsim validate realistic_triangle --docs docs/validation.md`` and commit the doc."""
    from quadsim.experiments.validate import validate
    from quadsim.scenario import load_scenario

    stored = load_run(data_path(DOC, "realistic_triangle_realloc"))
    run = essentials(validate(load_scenario("realistic_triangle"), tmp_path, rungs=["mujoco"]))
    want = [r for r in stored["rungs"] if r["name"] == "mujoco"]
    assert [r["source"] for r in run["rungs"]] == [r["source"] for r in want] == ["transfer", "relearned"]
    for got, ref in zip(run["rungs"], want):
        stale = "stale: rerun quadsim validate realistic_triangle --docs docs/validation.md"
        assert got["rms_m"] == pytest.approx(ref["rms_m"], rel=1e-9, abs=0), stale
        assert got["n_false_detections"] == ref["n_false_detections"]
        assert got["saturation_fraction"] == pytest.approx(ref["saturation_fraction"], rel=1e-9, abs=1e-12)
