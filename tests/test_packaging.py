"""The installed package holds every module of the repository."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    on_disk = set()
    for package, folder in config["package-dir"].items():
        for path in (ROOT / folder).rglob("*.py"):
            if "__pycache__" in path.parts:
                continue
            rel = path.parent.relative_to(ROOT / folder)
            on_disk.add(".".join([package, *rel.parts]))
    assert on_disk, "no package folder found"
    missing = sorted(on_disk - listed)
    assert not missing, f"package folders missing from pyproject's packages: {missing}"
    stale = sorted(listed - on_disk)
    assert not stale, f"pyproject lists packages with no folder: {stale}"
