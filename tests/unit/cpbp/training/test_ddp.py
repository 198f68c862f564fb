"""trainer=ddp: two CPU processes over gloo train two steps; ranks get disjoint windows."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from cpbp.data.module import _share

REPO = Path(__file__).resolve().parents[4]


def test_ranks_get_disjoint_equal_shares():
    indices = np.arange(11)
    shares = [_share(indices, rank, 2) for rank in range(2)]
    assert len(shares[0]) == len(shares[1]) == 5
    assert not set(shares[0]) & set(shares[1])


def test_two_steps_of_ddp_on_cpu_with_gloo(synth_cache, tmp_path):
    command = [
        sys.executable,
        "train.py",
        "trainer=ddp",
        "experiment=smoke",
        "+trainer.max_steps=2",
        "data.batch_size=2",  # two steps within the one train scenario's windows per rank
        f"data.root={synth_cache}",
        "data.prepare=null",
        "logger.tensorboard=false",
        f"hydra.run.dir={tmp_path}",
    ]
    result = subprocess.run(
        command, cwd=REPO, capture_output=True, text=True, timeout=240, env={**os.environ}
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-3000:]
    assert "distributed_backend=gloo" in output
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in output
    assert "`max_steps=2` reached" in output
    assert (tmp_path / "checkpoints" / "last.ckpt").is_file()
