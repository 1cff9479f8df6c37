"""The example plugins (examples/), installed with pip as real distributions, and the command line
run with them on the path."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def install(name: str, tmp_path_factory) -> Path:
    """examples/<name> installed (no dependencies, no index) into a folder of its own."""
    target = tmp_path_factory.mktemp("site")
    src = tmp_path_factory.mktemp("src") / "plugin"
    shutil.copytree(EXAMPLES / name, src)
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target), str(src)],
                   check=True, capture_output=True)
    return target


def vinebench(args, site: Path, cache: Path) -> subprocess.CompletedProcess:
    """`python -m vinebench ARGS` with the plugins of `site` importable and cache `cache`."""
    env = {**os.environ, "PYTHONPATH": str(site), "VINEBENCH_CACHE": str(cache)}
    return subprocess.run([sys.executable, "-m", "vinebench", *args], capture_output=True,
                          text=True, env=env)
