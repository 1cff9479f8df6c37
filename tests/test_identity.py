"""Records and report unchanged by a change of code that must not change them.

tests/data/identity_tiny.json holds the digests (tests/identity.py) of what tests.identity.COMMANDS
and a report made on the tiny twin with the code of the commit it names: two handcrafted methods
and MinkUNeXt-VINE trained with the smoke recipe, every field of the records as they load (their
detail files merged in) but the timings, the date, the code revision and the schema version (how
the record lies on disk), and every table of the report
(figures are not compared: their files embed the date). The same commands run with this code must
give the same digests. Float results depend on the processor and the library versions, so the
comparison holds on the environment the fixture was made in and is skipped elsewhere; remake the
fixture there with the code of the commit it names (tests/identity.py `make` and `digests`)."""

import json
import sys
from pathlib import Path

import pytest

from identity import digests, make

FIXTURE = json.loads((Path(__file__).parent / "data" / "identity_tiny.json").read_text())

pytestmark = pytest.mark.integration


def _environment() -> dict:
    from vinebench.provenance import provenance

    prov = provenance("cpu", 0)
    return {key: prov[key] for key in FIXTURE["environment"]}


def test_records_and_report_are_those_of_the_code_before(tiny_twins_cache, tmp_path):
    if _environment() != FIXTURE["environment"]:
        pytest.skip(f"the fixture was made on {FIXTURE['environment']}, not {_environment()}")
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "synth").symlink_to(tiny_twins_cache / "synth")  # read only: the twins, not the models
    got, want = _flat(digests(make(sys.executable, cache, tmp_path))), _flat(FIXTURE["digests"])
    moved = sorted(key for key in set(got) | set(want) if got.get(key) != want.get(key))
    assert not moved, f"changed since commit {FIXTURE['made_with_commit'][:12]}: {moved}"


def _flat(found: dict) -> dict[str, str]:
    return {f"{name} {key}": digest for name, parts in found.items()
            for key, digest in (parts.items() if isinstance(parts, dict) else [("", parts)])}
