"""The command line's handlers: ``quadsim run | learn | compare | envelope | validate | calibrate-detector | sweep | render |
scenarios | warmup``.

Each handler takes the parsed arguments (:func:`quadsim.cli.build_parser`), calls the layer below
(``quadsim.run``, ``quadsim.experiments``, ...; imported where a command needs it, so a command loads
only what it runs) and returns the exit code: 0 success, 1 unexpected error, 2 bad input (nothing
written), 3 the run stopped early (log and metrics written up to the stop, marked with its kind),
4 no usable off-screen GL backend for rendering.
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

EXIT_OK, EXIT_ERROR, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_RENDER = 0, 1, 2, 3, 4


def report_error(msg: str) -> None:
    print(f"quadsim: error: {msg}", file=sys.stderr)


def _load(args):
    from quadsim.scenario import load_scenario

    return load_scenario(args.scenario, args.set)


def _cache(args):
    from quadsim.learning.cache import CacheSettings

    return CacheSettings(args.cache_dir, use=not args.no_cache)


def _out_dir(args, scenario, default_leaf: str | None = None) -> Path:
    if args.out:
        return Path(args.out)
    return Path("runs") / (scenario.name if default_leaf is None else f"{scenario.name}_{default_leaf}")


def cmd_run(args) -> int:
    from quadsim.assembly.network_build import cut_off_lines
    from quadsim.assembly.spec import fault_feasibility, run_spec
    from quadsim.run import fly, summary_table, write_outputs
    from quadsim.sim.feasibility import feasibility_lines

    scenario = _load(args)
    out = _out_dir(args, scenario)
    for line in feasibility_lines(fault_feasibility(scenario)):
        print(line)
    for line in cut_off_lines(run_spec(scenario)):
        print(line)
    result = fly(scenario, progress=not args.quiet, cache=_cache(args), processes=args.processes)
    metrics = write_outputs(scenario, result, out, figures=not args.no_figures)
    print(summary_table(metrics))
    print(f"outputs in {out}/")
    if args.video:
        code = _render(out, None, "follow", 640, 480, 30, progress=not args.quiet)
        if code:
            return code
    return EXIT_DIVERGED if result.diverged else EXIT_OK


def cmd_learn(args) -> int:
    from quadsim.learning.cache import learn_and_write

    scenario = _load(args)
    out = _out_dir(args, scenario, "policy")
    report = learn_and_write(scenario, out, progress=not args.quiet, cache=_cache(args))
    from quadsim.learning.report import report_table

    print(report_table(report))
    print(f"policy in {out}/policy.npz, report in {out}/learning_report.json")
    return EXIT_OK


def _csv(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def cmd_compare(args) -> int:
    from quadsim.experiments.common import parse_params
    from quadsim.experiments.compare import compare, comparison_table

    scenario = _load(args)
    out = _out_dir(args, scenario, "compare")
    controllers = _csv(args.controllers)
    report = compare(
        scenario,
        controllers,
        _csv(args.plants),
        out,
        progress=not args.quiet,
        cache=_cache(args),
        threshold=args.threshold,
        workers=args.workers,
        scheduler=args.scheduler,
        params=parse_params(args.params, controllers, scenario.name),
    )
    print(comparison_table(report))
    print(f"outputs in {out}/")
    return EXIT_ERROR if any(r.get("error") for r in report["runs"]) else EXIT_OK


def _levels(text: str, source: str) -> list[float]:
    from quadsim.scenario import ScenarioError

    try:
        return [float(x) for x in _csv(text)]
    except ValueError:
        raise ScenarioError(source, "--levels", f"not a comma-separated list of numbers: {text!r}") from None


def cmd_envelope(args) -> int:
    from quadsim.experiments.envelope import envelope, envelope_table

    scenario = _load(args)
    out = _out_dir(args, scenario, "envelope")
    report = envelope(
        scenario,
        controllers=_csv(args.controllers),
        plants=_csv(args.plants) if args.plants else [scenario.plant],
        quad=args.quad,
        rotor=args.rotor,
        levels=_levels(args.levels, scenario.name) if args.levels else None,
        threshold=args.threshold,
        out_dir=out,
        progress=not args.quiet,
        cache=_cache(args),
        workers=args.workers,
        scheduler=args.scheduler,
    )
    print(envelope_table(report))
    print(f"outputs in {out}/")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from quadsim.experiments.sweep import run_sweep
    from quadsim.experiments.sweep_file import find_sweep

    out = Path(args.out) if args.out else Path("runs") / f"{find_sweep(args.sweep).stem}_sweep"
    summary = run_sweep(
        args.sweep,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet,
        cache=_cache(args),
        force=args.force,
        overrides=args.set,
    )
    print(summary["summary"])
    print(f"outputs in {out}/ (sweep.md, results.parquet, results.csv, figures/; one row per point in points/)")
    return EXIT_ERROR if summary["interrupted"] or summary["failed"] else EXIT_OK


def _render(run_dir: Path, out, camera, width, height, fps, progress: bool, quality: str = "fast") -> int:
    from quadsim.output.render import render_run
    from quadsim.output.video import RenderBackendError

    try:
        path = render_run(run_dir, out=out, camera=camera, width=width, height=height, fps=fps, progress=progress, quality=quality)
    except RenderBackendError as exc:
        report_error(str(exc))
        return EXIT_RENDER
    print(f"video: {path}")
    return EXIT_OK


def _validate_command(args) -> str:
    """The ``quadsim validate`` command line that reproduces the run (scenario, ``--set``, ``--rungs``, ``--threshold``)."""
    import shlex

    words = ["quadsim", "validate", args.scenario]
    for item in args.set or []:
        words += ["--set", item]
    if args.rungs is not None:
        words += ["--rungs", args.rungs]
    if args.threshold is not None:
        words += ["--threshold", f"{args.threshold:g}"]
    return shlex.join(words)


def cmd_validate(args) -> int:
    from quadsim.experiments.common import json_ready
    from quadsim.experiments.validate import validate
    from quadsim.experiments.validate_docs import essentials, load_run, require_region, write_docs
    from quadsim.scenario import ScenarioError

    scenario = _load(args)
    key = f"{scenario.name}_{scenario.controller.name}"
    if args.from_json is not None:
        if args.docs is None:
            raise ScenarioError(args.from_json, "--from", "give --docs FILE: --from only rewrites a doc's table from a run")
        run = load_run(args.from_json)
        if (run["scenario"], run["controller"]) != (scenario.name, scenario.controller.name):
            raise ScenarioError(
                args.from_json,
                "--from",
                f"is a run of {run['scenario']} with {run['controller']}, not {scenario.name} with {scenario.controller.name}",
            )
        require_region(args.docs, key)
        print(f"{args.docs}: region {key} rewritten from {write_docs(args.docs, run)}")
        return EXIT_OK
    if args.docs is not None:
        require_region(args.docs, key)  # before anything flies
    out = _out_dir(args, scenario, "validation")
    rungs = _csv(args.rungs) if args.rungs is not None else None
    command = _validate_command(args)
    report = validate(scenario, out, progress=not args.quiet, cache=_cache(args), threshold=args.threshold, rungs=rungs, command=command)
    name_w = max((len(e["name"]) for e in report["rungs"]), default=0)
    source_w = max((len(e["policy_learned_on"]) for e in report["rungs"]), default=0)
    for e in report["rungs"]:
        print(f"{e['name']:<{name_w}}  {e['policy_learned_on']:>{source_w}}: {e['verdict']}")
    print(f"outputs in {out}/ (validation.md, validation.json, validation.png, rungs/)")
    if args.docs is not None:
        print(f"{args.docs}: region {key} rewritten from {write_docs(args.docs, essentials(json_ready(report)))}")
    return EXIT_OK


def cmd_calibrate_detector(args) -> int:
    from quadsim.experiments.calibrate import calibrate_detector, calibration_lines

    scenario = _load(args)
    out = _out_dir(args, scenario, "calibration")
    report = calibrate_detector(
        scenario, out, seeds=args.seeds, duration=args.duration, margin=args.margin, progress=not args.quiet, cache=_cache(args)
    )
    for line in calibration_lines(report):
        print(line)
    print(f"outputs in {out}/ (calibration.json, calibration.png)")
    return EXIT_OK


def cmd_render(args) -> int:
    run_dir = Path(args.run_dir)
    for needed in ("log.npz", "team.xml"):
        if not (run_dir / needed).is_file():
            report_error(f"{run_dir}: not a run directory (no {needed})")
            return EXIT_BAD_INPUT
    try:
        return _render(run_dir, args.out, args.camera, args.width, args.height, args.fps, progress=not args.quiet, quality=args.quality)
    except (ValueError, KeyError, zipfile.BadZipFile) as exc:  # bad camera/size/fps, or a damaged log
        report_error(f"{run_dir}: {exc}")
        return EXIT_BAD_INPUT


def cmd_scenarios(args) -> int:
    from quadsim import resources

    for name in resources.shipped_scenario_names():
        path = resources.scenarios_dir() / f"{name}.yaml"
        print(f"{name:<24} {_first_comment(path)}")
    print(f"(in {resources.scenarios_dir()}; run one with: quadsim run NAME)")
    return EXIT_OK


def cmd_warmup(args) -> int:
    from quadsim.experiments.warmup import warmup

    warmup(args.scenario, progress=not args.quiet)
    return EXIT_OK


def _first_comment(path: Path) -> str:
    """The first comment line of a scenario file: its one-line description."""
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").strip()
    return ""
