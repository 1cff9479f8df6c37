"""Records and reports name no path of the machine that made them: a store under the cache folder
is `<cache>/...`, another store by its folder's name, and an ingested run's inputs by their names."""

from __future__ import annotations

import gzip
import json
import re
import subprocess
from pathlib import Path, PurePosixPath

from vinebench import results
from vinebench.data.store import DatasetStore
from vinebench.paths import portable_name
from vinebench.record import dataset_doc, without_input_paths
from vinebench.runner import RunOptions, run

ROOT = Path(__file__).resolve().parent.parent
# The first folders of machine paths (POSIX, macOS); a ROS topic such as /livox/lidar is not one.
MACHINE_ROOTS = {"home", "Users", "root", "tmp", "var", "work", "mnt", "media", "opt", "srv",
                 "scratch", "data", "private", "Volumes", "usr", "nix", "run", "proc"}
WINDOWS_PATH = re.compile(r"^[A-Za-z]:[\\/]")
PATH_IN_TEXT = re.compile(r"(?<![\w.<>/-])/(" + "|".join(sorted(MACHINE_ROOTS)) + r")/[\w.-]")


def machine_path(text: str) -> bool:
    """Whether a JSON string is a path of some machine."""
    if WINDOWS_PATH.match(text):
        return True
    path = PurePosixPath(text)
    return path.is_absolute() and len(path.parts) > 2 and path.parts[1] in MACHINE_ROOTS


def strings(doc, where: str = ""):
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from strings(value, f"{where}.{key}")
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            yield from strings(value, f"{where}[{i}]")
    elif isinstance(doc, str):
        yield where, doc


def committed(*folders: str) -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "-z", *folders], cwd=ROOT, capture_output=True,
                            check=True).stdout.decode().split("\0")
    return [ROOT / name for name in listed if name]


def paths_in(path: Path) -> list[str]:
    """The machine paths a committed file holds (a figure's pixels are not searched)."""
    if path.suffix == ".png":
        return []
    data = path.read_bytes()
    if path.suffix == ".gz":
        data = gzip.decompress(data)
    name = path.name.removesuffix(".gz")
    if name.endswith(".json"):
        return [f"{where}: {text}" for where, text in strings(json.loads(data))
                if machine_path(text)]
    return [match.group(0) for match in PATH_IN_TEXT.finditer(data.decode("latin-1"))]


def test_the_path_check_tells_a_machine_path_from_a_topic():
    assert machine_path("/work/cache-shared/synth/blt-default-v2-seed0")
    assert machine_path("/home/ana/.cache/vinebench/synth/x") and machine_path("C:\\data\\store")
    assert not machine_path("/livox/lidar") and not machine_path("/os_cloud_node/points")
    assert not machine_path("<cache>/synth/blt-default-v2-seed0")
    assert paths_in_text("see /tmp/x/run.log") and not paths_in_text("runs/tempo-vine/x.json")


def paths_in_text(text: str) -> bool:
    return bool(PATH_IN_TEXT.search(text))


def test_no_committed_record_or_report_holds_a_machine_path():
    files = committed("results", "reports")
    assert any(f.suffix == ".json" for f in files) and any(f.suffix == ".md" for f in files)
    found = {str(f.relative_to(ROOT)): p for f in files if (p := paths_in(f))}
    assert not found, found


def test_a_store_is_named_inside_the_cache_or_by_its_folder(tmp_path, isolated_cache):
    inside = isolated_cache / "synth" / "tempo-vine-tiny-v2-seed0"
    inside.mkdir(parents=True)
    assert portable_name(inside) == "<cache>/synth/tempo-vine-tiny-v2-seed0"
    assert portable_name(isolated_cache) == "<cache>"
    assert portable_name(tmp_path / "elsewhere" / "store") == "store"
    source = {"kind": "synthetic twin", "ingest": {"runs": {
        "a": {"inputs": ["/work/x/.build-1/bags/2023-03-21/run1/rosbag2_1", "/tmp/y/b.bag"]},
        "b": {"recording": "r"}}}}
    cut = without_input_paths(source)
    assert cut["ingest"]["runs"]["a"]["inputs"] == ["rosbag2_1", "b.bag"]
    assert cut["ingest"]["runs"]["b"] == {"recording": "r"} and cut["kind"] == "synthetic twin"
    assert source["ingest"]["runs"]["a"]["inputs"][1] == "/tmp/y/b.bag"  # the store's own meta


def test_a_record_names_its_store_without_the_machine_path(zone_store, tmp_path):
    store = DatasetStore.open(zone_store)
    doc = dataset_doc(store)
    assert doc["store"] == zone_store.name and doc["fingerprint"] == store.fingerprint
    res = run(RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                         out=tmp_path / "out", quiet=True, cache=False))
    assert not [w for w, text in strings(results.load(res.path)) if machine_path(text)]


def test_an_older_record_with_the_stores_machine_path_is_still_read_and_reused(zone_store,
                                                                               tmp_path):
    opts = RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                      out=tmp_path / "out", quiet=True, cache=False)
    first = run(opts)
    older = json.loads(first.path.read_text())
    older["dataset"]["store"] = "/home/someone/.cache/vinebench/stores/tempo"
    first.path.write_text(json.dumps(older, indent=1))
    assert results.load(first.path)["dataset"]["store"].startswith("/home/someone")
    again = run(opts)
    assert again.reused and again.record["recall_at"] == first.record["recall_at"]


def test_a_records_store_name_leads_back_to_the_folder_on_this_machine(tmp_path, isolated_cache):
    from vinebench.paths import folder_of
    from vinebench.regression.invariants import refresh_command

    assert folder_of("<cache>/stores/tempo") == isolated_cache / "stores" / "tempo"
    assert folder_of("<cache>") == isolated_cache
    assert folder_of("/home/someone/stores/tempo") == Path("/home/someone/stores/tempo")
    assert folder_of("tempo") is None and folder_of(None) is None
    record = {"method": {"spec": "scan_context"}, "protocol": {"name": "tempo_livox_zones"},
              "dataset": {"synthetic": False, "store": "<cache>/stores/tempo"}}
    path = tmp_path / "runs" / "tempo-vine" / "tempo_livox_zones" / "scan_context.json"
    assert f"--data {isolated_cache / 'stores' / 'tempo'} " in refresh_command(record, path)
    record["dataset"]["store"] = "tempo"
    assert "--data STORE " in refresh_command(record, path)
