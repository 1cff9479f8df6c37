"""The example plugin of a learned method (examples/vinebench-height-net), installed with pip and
trained, run and reported on the tiny twin through the command line only: its own `paper` recipe
through --recipe paper, its own `cpu` recipe through --recipe auto on the CPU."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from plugins import install, vinebench


pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    return install("vinebench-height-net", tmp_path_factory)


def _vinebench(args, site: Path, cache: Path) -> subprocess.CompletedProcess:
    done = vinebench(args, site, cache)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def test_the_learned_plugin_trains_runs_and_reports_with_its_own_recipes(site, tiny_twins_cache,
                                                                        tmp_path):
    cache, models, out = tiny_twins_cache, tmp_path / "models", tmp_path / "results"
    listed = json.loads(_vinebench(["list", "methods", "--json"], site, cache).stdout)
    row = next(r for r in listed if r["name"] == "height_net")
    assert (row["kind"], row["dim"], row["params"]) == ("learned", 16, 64 * 32 + 32 + 32 * 16 + 16)

    where = ["--protocol", "tempo_livox_zones", "--preset", "tiny", "--models", str(models)]
    trained = _vinebench(["train", "--method", "height_net", "--recipe", "paper", "--quiet",
                          *where], site, cache)
    assert "recipe paper: 8 epochs of batches of 64" in trained.stdout
    (folder,) = (models / "height_net").iterdir()
    assert folder.name.startswith("paper-seed42-")

    ran = _vinebench(["run", "--method", "height_net", "--recipe", "paper", "--out", str(out),
                      "--quiet", *where], site, cache)
    assert "the kept model" in ran.stdout  # the model `train` made, found by its key
    record = json.loads((out / "tempo-vine" / "tempo_livox_zones" / "height_net.json").read_text())
    plan = record["training"]["plan"]
    assert plan["recipe"] == "paper" and plan["settings"]["epochs"] == 8
    assert plan["settings"]["schedule"]["milestones"] == [6]
    assert record["queries_evaluated"] > 0 and record["method"]["weights_hash"] != "none"

    auto = tmp_path / "auto"
    _vinebench(["train", "--method", "height_net", "--quiet", *where], site, cache)
    _vinebench(["run", "--method", "height_net", "--out", str(auto), "--quiet", *where], site, cache)
    record = json.loads((auto / "tempo-vine" / "tempo_livox_zones" / "height_net.json").read_text())
    plan = record["training"]["plan"]
    assert plan["recipe"] == "cpu" and plan["settings"]["max_batches"] == 8  # auto on the CPU

    report = tmp_path / "report"
    _vinebench(["report", "--results", str(out), "--out", str(report), "--only", "records",
                "--format", "md,csv"], site, cache)
    assert "height_net" in (report / "tables" / "records.md").read_text()
    assert "height_net" in (report / "report.md").read_text()


def test_auto_on_cuda_is_the_plugins_paper_recipe(site, tmp_path):
    code = ("import json\nfrom vinebench.train.recipes import recipe\n"
            "print(json.dumps(recipe('auto', 'cuda').plan('height_net').to_json()))")
    env = {**os.environ, "PYTHONPATH": str(site), "VINEBENCH_CACHE": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          check=True)
    plan = json.loads(done.stdout)
    assert plan["recipe"] == "paper" and plan["settings"]["batch_size"] == 64
