import json
import subprocess
import sys
from pathlib import Path

import pytest

from plugins import install, vinebench
from vinebench.errors import UnknownNameError, VinebenchError
from vinebench.registry import Registry, build_method, methods, parse_method_spec, protocols


def test_builtin_names_are_registered():
    assert {"random", "scan_context", "fpfh"} <= set(methods.names())
    assert {"tempo_livox_zones", "tempo_velo_zones", "blt_zones"} <= set(protocols.names())


def test_unknown_names_are_answered_with_the_closest_known_ones():
    with pytest.raises(UnknownNameError, match="did you mean 'scan_context'"):
        methods.resolve("scancontext")
    with pytest.raises(UnknownNameError, match="did you mean 'tempo_livox_zones'"):
        protocols.resolve("tempo_livox_zone")
    with pytest.raises(UnknownNameError, match="no variant 'shfit'; did you mean 'shift'"):
        build_method("scan_context+shfit")
    with pytest.raises(UnknownNameError, match="names no variant"):
        parse_method_spec("scan_context+")


def test_duplicate_names_are_refused():
    reg = Registry("method", "vinebench.no-such-group", "vinebench.methods.catalogue")
    with pytest.raises(VinebenchError, match="already registered"):
        reg.register("random", "somewhere:ENTRY")
    reg.register("mine", "vinebench.methods.random_baseline:ENTRY")
    assert reg.load("mine").meta.name == "random"
    with pytest.raises(VinebenchError, match="already registered"):
        reg.register("mine", "other:ENTRY")


def test_a_target_that_does_not_import_is_a_clear_error():
    reg = Registry("method", "vinebench.no-such-group", "vinebench.methods.catalogue")
    reg.register("ghost", "no_such_module_xyz:ENTRY")
    with pytest.raises(VinebenchError, match="cannot be loaded from no_such_module_xyz:ENTRY"):
        reg.load("ghost")


def test_listing_imports_no_torch():
    code = ("import sys, json; from vinebench.commands.listing import method_rows, protocol_rows; "
            "rows = method_rows(); protocol_rows(); "
            "print(json.dumps(['torch' in sys.modules, len(rows)]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    torch_loaded, n = json.loads(out.stdout)
    assert not torch_loaded and n >= 3


HEAVY = ("pandas", "scipy", "sklearn", "torch", "open3d")


@pytest.mark.parametrize("argv", [["list", "methods"], ["list", "protocols"], ["--help"],
                                  ["--version"], ["train", "--help"], ["bench", "train", "--help"]])
def test_the_command_line_answers_cheap_commands_without_heavy_imports(argv):
    # The console script's own path: parse, run, exit, then report what got imported.
    code = ("import json, sys\n"
            "from vinebench.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip(), "the command printed nothing"
    assert json.loads(done.stderr.strip().splitlines()[-1]) == []


def test_list_json_has_the_documented_fields(capsys):
    from vinebench.cli import main

    assert main(["list", "methods", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    sc = next(r for r in rows if r["name"] == "scan_context")
    assert {"name", "kind", "dim", "similarity", "params", "description"} <= set(sc)
    assert sc["kind"] == "handcrafted" and sc["similarity"] == "cosine" and sc["dim"] == 1200
    assert main(["list", "protocols", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert next(r for r in rows if r["name"] == "blt_zones")["dataset"] == "blt"


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    """The example plugin installed as a real distribution into a folder of its own."""
    return install("vinebench-height-histogram", tmp_path_factory)


def test_an_installed_plugin_is_listed_and_runs(plugin_site, zone_store, tmp_path, isolated_cache):
    listed = vinebench(["list", "methods", "--json"], plugin_site, isolated_cache)
    assert listed.returncode == 0, listed.stderr
    row = next(r for r in json.loads(listed.stdout) if r["name"] == "height_histogram")
    assert row["dim"] == 32 and row["similarity"] == "cosine"
    listed = vinebench(["list", "protocols"], plugin_site, isolated_cache)
    assert "tempo_livox_zones_circles" in listed.stdout
    ran = vinebench(["run", "--method", "height_histogram", "--protocol", "tempo_livox_zones_circles",
                      "--data", str(zone_store), "--out", str(tmp_path / "out"), "--quiet"],
                     plugin_site, isolated_cache)
    assert ran.returncode == 0, ran.stderr
    record = json.loads((tmp_path / "out" / "tempo-vine" / "tempo_livox_zones_circles" /
                         "height_histogram.json").read_text())
    assert record["method"]["name"] == "height_histogram" and record["queries_evaluated"] > 0
    assert record["protocol"]["config"]["shape"] == "circle"
