"""`--scheduler`: a sweep (and an envelope) on a separately started Dask scheduler with two
workers, on loopback only, give the same rows as in this process.

The scheduler and the workers are ``python -m distributed.cli.dask_scheduler`` and
``python -m distributed.cli.dask_worker`` of this interpreter (the same virtualenv, so they
import quadsim; run from the repository's root), each in its own process group; the
fixture's teardown ends those groups whatever the test did.  Every point is a 2 s paper-scenario run with the model's policies
(nothing is learned), the fault at t = 0.  Rows are compared with the timing columns left out.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsim.cli import main
from quadsim.experiments.rows import TIMING_COLUMNS
from quadsim.experiments.sweep import run_sweep

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parent.parent
PAPER = str(REPO / "scenarios" / "paper_triangle.yaml")
SWEEP = {
    "base": PAPER,
    "set": ["controller.policy=model", "duration=2", "faults=[{quad: 1, rotor: 1, effectiveness: 1.0, time: 0.0}]"],
    "axes": [
        {"path": "faults.1.effectiveness", "values": [0.9, 0.4]},
        {"path": "controller.name", "values": ["nominal", "ftc"]},
    ],
}
START_TIMEOUT_S = 45.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """End a process group this fixture started: SIGTERM, then SIGKILL if it lingers."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # anything the group left behind
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """The address of a running `dask scheduler` with two one-thread workers, all on 127.0.0.1."""
    from dask.distributed import Client

    logs = tmp_path_factory.mktemp("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, MUJOCO_GL="disable")  # this interpreter's virtualenv holds quadsim: no PYTHONPATH needed
    commands = [
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        *[
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_worker",
                address,
                "--host",
                "127.0.0.1",
                "--nthreads",
                "1",
                "--nworkers",
                "1",
                "--no-dashboard",
                "--name",
                f"w{i}",
                "--local-directory",
                str(logs / f"w{i}"),
            ]
            for i in range(2)
        ],
    ]
    procs: list[subprocess.Popen] = []
    try:
        for k, cmd in enumerate(commands):
            with open(logs / f"{k}.log", "w") as log:
                procs.append(subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
            if k == 0:
                _wait_for_port(port, procs[0], logs / "0.log")
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
            workers = client.scheduler_info()["workers"]
        assert sorted(w["name"] for w in workers.values()) == ["w0", "w1"]
        assert all(addr.startswith("tcp://127.0.0.1:") for addr in workers)
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


def _wait_for_port(port: int, proc: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the scheduler exited ({proc.returncode}): {log.read_text()[-2000:]}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(f"the scheduler did not listen on {port}: {log.read_text()[-2000:]}")


def deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def test_a_sweep_on_a_running_scheduler_gives_the_rows_of_one_in_process(scheduler, tmp_path):
    local = run_sweep(SWEEP, tmp_path / "local", workers=0, progress=False, figures=False)
    remote = run_sweep(SWEEP, tmp_path / "remote", scheduler=scheduler, progress=False, figures=False)
    assert (remote["points"], remote["done"], remote["failed"], remote["run_now"]) == (4, 4, 0, 4)
    assert deterministic(remote["rows"]) == deterministic(local["rows"])
    rows = remote["rows"]
    # real flights: the swept values, a hash per point, numbers that differ from point to point
    assert [(r["faults.1.effectiveness"], r["controller.name"]) for r in rows] == [
        (0.9, "nominal"),
        (0.9, "ftc"),
        (0.4, "nominal"),
        (0.4, "ftc"),
    ]
    assert len({r["key"] for r in rows}) == 4 and all(r["status"] in ("ok", "diverged") for r in rows)
    assert len({r["worst_rms_error_post_fault_m"] for r in rows}) == 4


def test_an_envelope_on_a_running_scheduler_writes_the_same_file(scheduler, tmp_path):
    args = [
        "envelope",
        PAPER,
        "--set",
        "duration=3",
        "--set",
        "controller.policy=model",
        "--set",
        "faults=[{quad: 1, rotor: 1, effectiveness: 0.7, time: 0.5}]",
        "--controllers",
        "ftc",
        "--plants",
        "mujoco",
        "--levels",
        "1.0,0.5",
        "--quiet",
    ]
    assert main([*args, "--out", str(tmp_path / "local"), "--workers", "0"]) == 0
    assert main([*args, "--out", str(tmp_path / "remote"), "--scheduler", scheduler]) == 0
    local = (tmp_path / "local" / "envelope.json").read_text()
    assert (tmp_path / "remote" / "envelope.json").read_text() == local
    assert [r["effectiveness"] for r in json.loads(local)["runs"]] == [1.0, 0.5]
