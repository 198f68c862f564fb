"""A real two-node Ray cluster on this machine: a head and a second node started with
``ray start`` (separate temp folders, one CPU each), the README's ``ray job submit`` recipe
run against the head's dashboard, Ray's own task records checked for both nodes, and the
tables compared with a sequential run. ``ray stop`` at the end stops every Ray process of
this user on the machine, so the test is in the slow suite, run on its own."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tests.shards import table_hashes, write_shards

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray(*args: str, env: dict[str, str], timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / "ray"), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=REPO,  # `--working-dir .` ships the checkout
    )


@pytest.fixture
def cluster():
    """The head's dashboard address, with a second node joined; both stopped after."""
    # short temp folders: Ray's socket paths under them must fit AF_UNIX's 107 bytes
    temp = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))
    # the nodes run jobs with the tools of this environment on their PATH, as a cluster
    # image with the package installed would
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    gcs, dashboard = _free_port(), _free_port()
    head = _ray(
        "start", "--head", f"--port={gcs}", "--num-cpus=1",
        "--dashboard-host=127.0.0.1", f"--dashboard-port={dashboard}",
        f"--temp-dir={temp / 'head'}", env=env,
    )  # fmt: skip
    try:
        assert head.returncode == 0, head.stderr[-3000:]
        node = _ray(
            "start", f"--address=127.0.0.1:{gcs}", "--num-cpus=1",
            f"--temp-dir={temp / 'node'}", env=env,
        )  # fmt: skip
        assert node.returncode == 0, node.stderr[-3000:]
        yield f"http://127.0.0.1:{dashboard}", env
    finally:
        _ray("stop", "--force", env=env)
        shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.slow
def test_ray_job_submit_runs_shards_on_both_nodes_with_the_sequential_contents(
    cluster, tmp_path, scenario_bytes
):
    from ray.util.state import list_tasks

    address, env = cluster
    inputs = tmp_path / "in"
    write_shards(inputs, scenario_bytes, 8, 2)
    stages = ["stage=windows", "+stages=[windows,maps]", f"input={inputs}", "progress=false"]
    sequential = tmp_path / "sequential"
    local = subprocess.run(
        [str(BIN / "womd-prep"), *stages, f"out={sequential}"], capture_output=True, text=True
    )
    assert local.returncode == 0, local.stderr
    out = tmp_path / "on_the_cluster"
    # the README's recipe (Scaling out), against this cluster
    submitted = _ray(
        "job", "submit", "--address", address, "--working-dir", ".", "--",
        "womd-prep", *stages, f"out={out}", "executor=ray", "executor.address=auto",
        env=env, timeout=300,
    )  # fmt: skip
    assert submitted.returncode == 0, submitted.stdout[-3000:] + submitted.stderr[-3000:]
    assert "windows: 8 shards (8 run, 0 up to date)" in submitted.stdout
    tasks = list_tasks(
        address=address, filters=[("func_or_class_name", "=", "run_shard")], detail=True
    )
    assert len(tasks) == 8
    assert {t.state for t in tasks} == {"FINISHED"}
    assert len({t.node_id for t in tasks}) == 2, "every shard ran on one node"
    assert table_hashes(out) == table_hashes(sequential)
