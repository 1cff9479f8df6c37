"""Real training processes: SIGKILL and resume end bit-identical; two DDP ranks train the model of
one process with the same global batch."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from trainfixtures import FAST, line_store

pytestmark = pytest.mark.integration

EPOCHS = "8"


def command(store: Path, out: Path, *extra: str) -> list[str]:
    return ["-m", "vinebench", "train", "--method", "minkloc3dv2", "--protocol",
            "tempo_livox_zones", "--data", str(store), *FAST, "--epochs", EPOCHS, "--out", str(out),
            "--quiet", *extra]


def environment(cache: Path) -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "VINEBENCH_CACHE": str(cache)}


def weights(out: Path) -> dict[str, torch.Tensor]:
    (path,) = out.glob("minkloc3dv2/*/model.pth")
    return torch.load(path, weights_only=True)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The store, and the weights of an uninterrupted single-process run."""
    root = tmp_path_factory.mktemp("processes")
    store = line_store(root / "store")
    out = root / "uninterrupted"
    env = environment(root / "cache")
    subprocess.run([sys.executable, *command(store, out)], check=True, env=env, timeout=300)
    return root, store, env, weights(out)


def test_a_killed_run_resumes_to_bit_identical_weights(reference):
    root, store, env, want = reference
    out = root / "killed"
    proc = subprocess.Popen([sys.executable, *command(store, out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240
    while not list(out.glob("minkloc3dv2/*/checkpoint.pth")):
        assert proc.poll() is None, f"training ended before its first checkpoint: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not list(out.glob("minkloc3dv2/*/model.json")), "the run finished before the kill"
    (checkpoint,) = out.glob("minkloc3dv2/*/checkpoint.pth")
    epoch = torch.load(checkpoint, weights_only=True)["sampler"]["epoch"]
    assert 1 <= epoch < int(EPOCHS)

    refused = subprocess.run([sys.executable, *command(store, out)], env=env, capture_output=True,
                             text=True, timeout=300)
    assert refused.returncode == 2 and "pass --resume" in refused.stderr
    resumed = subprocess.run([sys.executable, *command(store, out, "--resume")], env=env,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resuming minkloc3dv2 at epoch {epoch + 1}/{EPOCHS}" in resumed.stdout
    got = weights(out)
    assert got.keys() == want.keys()
    for name in want:
        assert torch.equal(got[name], want[name]), name
    assert not list(out.glob("minkloc3dv2/*/checkpoint.pth"))


def test_two_ddp_ranks_train_the_single_process_model(reference):
    root, store, env, want = reference
    out = root / "ddp"
    done = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                           "--nproc_per_node", "2", *command(store, out)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("trained in") == 1  # only rank 0 speaks
    got = weights(out)
    assert got.keys() == want.keys()
    for name in want:
        if want[name].is_floating_point():
            torch.testing.assert_close(got[name], want[name], rtol=1e-4, atol=1e-5, msg=name)
        else:
            assert torch.equal(got[name], want[name]), name
