"""Command line: ``quadsim run | learn | compare | envelope | render``.

Exit codes: 0 success, 1 unexpected error, 2 bad input (nothing written),
3 the run diverged (log and metrics written, marked as diverged), 4 no usable
off-screen GL backend for rendering (no partial video written).
"""

from __future__ import annotations

import argparse
import os
import sys
import zipfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

EXIT_OK, EXIT_ERROR, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_RENDER = 0, 1, 2, 3, 4


def _err(msg: str) -> None:
    print(f"quadsim: error: {msg}", file=sys.stderr)


def _load(args):
    from quadsim.scenario import load_scenario

    return load_scenario(args.scenario, args.set)


def _out_dir(args, scenario, default_leaf: str | None = None) -> Path:
    if args.out:
        return Path(args.out)
    return Path("runs") / (scenario.name if default_leaf is None else f"{scenario.name}_{default_leaf}")


def cmd_run(args) -> int:
    from quadsim.run import execute, summary_table, write_outputs

    scenario = _load(args)
    out = _out_dir(args, scenario)
    result = execute(scenario, progress=not args.quiet)
    metrics = write_outputs(scenario, result, out)
    print(summary_table(metrics))
    print(f"outputs in {out}/")
    if args.video:
        code = _render(out, None, "follow", 640, 480, 30, progress=not args.quiet)
        if code:
            return code
    return EXIT_DIVERGED if result.diverged else EXIT_OK


def cmd_learn(args) -> int:
    from quadsim.learning import learn_and_write

    scenario = _load(args)
    out = _out_dir(args, scenario, "policy")
    report = learn_and_write(scenario, out, progress=not args.quiet)
    from quadsim.learning import report_table

    print(report_table(report))
    print(f"policy in {out}/policy.npz, report in {out}/learning_report.json")
    return EXIT_OK


def _csv(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def cmd_compare(args) -> int:
    from quadsim.compare import compare, comparison_table

    scenario = _load(args)
    out = _out_dir(args, scenario, "compare")
    report = compare(scenario, _csv(args.controllers), _csv(args.plants), out, progress=not args.quiet)
    print(comparison_table(report))
    print(f"outputs in {out}/")
    return EXIT_OK


def _levels(text: str, source: str) -> list[float]:
    from quadsim.scenario import ScenarioError

    try:
        return [float(x) for x in _csv(text)]
    except ValueError:
        raise ScenarioError(source, "--levels", f"not a comma-separated list of numbers: {text!r}") from None


def cmd_envelope(args) -> int:
    from quadsim.envelope import envelope, envelope_table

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
    )
    print(envelope_table(report))
    print(f"outputs in {out}/")
    return EXIT_OK


def _render(run_dir: Path, out, camera, width, height, fps, progress: bool, quality: str = "fast") -> int:
    from quadsim.render import RenderBackendError, render_run

    try:
        path = render_run(
            run_dir, out=out, camera=camera, width=width, height=height, fps=fps, progress=progress, quality=quality
        )
    except RenderBackendError as exc:
        _err(str(exc))
        return EXIT_RENDER
    print(f"video: {path}")
    return EXIT_OK


def cmd_render(args) -> int:
    run_dir = Path(args.run_dir)
    for needed in ("log.npz", "team.xml"):
        if not (run_dir / needed).is_file():
            _err(f"{run_dir}: not a run directory (no {needed})")
            return EXIT_BAD_INPUT
    try:
        return _render(
            run_dir, args.out, args.camera, args.width, args.height, args.fps, progress=not args.quiet, quality=args.quality
        )
    except (ValueError, KeyError, zipfile.BadZipFile) as exc:  # bad camera/size/fps, or a damaged log
        _err(f"{run_dir}: {exc}")
        return EXIT_BAD_INPUT


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadsim", description="Fault-tolerant formation flight of quadrotor teams.")
    sub = p.add_subparsers(dest="command", required=True)

    def scenario_args(sp):
        sp.add_argument("scenario", help="scenario YAML file")
        sp.add_argument("--out", help="output folder (default runs/<scenario name>[_<command>])")
        sp.add_argument(
            "--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a field (value is YAML)"
        )
        sp.add_argument("--quiet", action="store_true", help="no progress bars")

    sp = sub.add_parser("run", help="fly a scenario headless: log, metrics, figures")
    scenario_args(sp)
    sp.add_argument("--video", action="store_true", help="render video.mp4 after the run")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("learn", help="learn the position and attitude policies by off-policy IRL")
    scenario_args(sp)
    sp.set_defaults(func=cmd_learn)

    sp = sub.add_parser("compare", help="run several controllers on several plants under the same faults")
    scenario_args(sp)
    sp.add_argument("--controllers", default="ftc,ftc_practical,nominal,model_based")
    sp.add_argument("--plants", default="mujoco,paper")
    sp.set_defaults(func=cmd_compare)

    sp = sub.add_parser("envelope", help="sweep one rotor's effectiveness: where does each controller hold?")
    scenario_args(sp)
    sp.add_argument("--controllers", default="ftc,ftc_practical,nominal")
    sp.add_argument("--plants", default=None, help="default: the scenario's plant")
    sp.add_argument("--quad", type=int, default=1, help="faulty quadrotor (1-based)")
    sp.add_argument("--rotor", type=int, default=1, help="faulty rotor (1-4)")
    sp.add_argument("--levels", default=None, help="comma-separated effectiveness values (default 1.0 … 0.05)")
    sp.add_argument("--threshold", type=float, default=0.2, help="post-fault RMS error bound [m]")
    sp.set_defaults(func=cmd_envelope)

    sp = sub.add_parser("render", help="render a finished run directory to MP4 (off-screen)")
    sp.add_argument("run_dir")
    sp.add_argument("--out", default=None, help="video file (default RUN_DIR/video.mp4)")
    sp.add_argument("--camera", default="follow", help="follow | wide | quad{i} (0-based: quad0 chases q1)")
    sp.add_argument("--width", type=int, default=640)
    sp.add_argument("--height", type=int, default=480)
    sp.add_argument("--fps", type=int, default=30)
    sp.add_argument("--quality", choices=("fast", "high"), default="fast", help="high: shadows, reflections, 4x MSAA (slower)")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_render)
    return p


def _mujoco_importable() -> bool:
    """MuJoCo imports (with a broken GL library, PyOpenGL fails inside ``import mujoco``)."""
    try:
        import mujoco  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any failure here is the GL stack's
        _err(
            f"cannot import MuJoCo with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({type(exc).__name__}: {exc}). "
            "Off-screen rendering needs EGL (Debian: libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6); "
            "or set MUJOCO_GL=egl"
        )
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    from quadsim.scenario import ScenarioError

    args = build_parser().parse_args(argv)
    if not _mujoco_importable():
        return EXIT_RENDER
    try:
        return args.func(args)
    except ScenarioError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    except (FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError) as exc:
        _err(f"cannot write the outputs: {exc}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
