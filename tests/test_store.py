import json

import numpy as np
import pandas as pd
import pytest

from conftest import cloud_at, make_store, scan_rows
from vinebench.data.store import DatasetStore
from vinebench.data.store_write import RunData, write_store
from vinebench.errors import DataError


def test_store_round_trips_scans_and_index(tmp_path):
    xy = np.array([[405156.0, 5025041.0], [405157.0, 5025042.0]])
    root = make_store(tmp_path / "s", {("2024-02-15", "run1"): xy})
    store = DatasetStore.open(root)
    assert len(store.table) == 2 and store.dataset == "tempo-vine"
    assert np.array_equal(store.cloud(1), cloud_at(xy[1], 1))
    assert store.table["easting"].tolist() == xy[:, 0].tolist()
    assert store.table["month"].dtype.kind == "i" and store.table["campaign"].iloc[0] == "2024-02-15"


def test_adding_a_run_keeps_the_others_and_replacing_one_replaces_it_whole(tmp_path):
    xy = np.array([[405156.0, 5025041.0], [405157.0, 5025042.0], [405158.0, 5025043.0]])
    root = make_store(tmp_path / "s", {("2024-02-15", "run1"): xy})
    first = DatasetStore.open(root).fingerprint
    make_store(root, {("2024-02-15", "run2"): xy[:2]})
    store = DatasetStore.open(root)
    assert store.table.groupby("run").size().to_dict() == {"run1": 3, "run2": 2}
    make_store(root, {("2024-02-15", "run1"): xy[:1]})
    store = DatasetStore.open(root)
    assert store.table.groupby("run").size().to_dict() == {"run1": 1, "run2": 2}
    assert store.fingerprint != first
    assert len(list((root / "scans").iterdir())) == 2 and len(list(root.glob("index-*.csv"))) == 1


def test_an_interrupted_write_leaves_the_store_as_it_was(tmp_path):
    xy = np.array([[405156.0, 5025041.0], [405157.0, 5025042.0]])
    root = make_store(tmp_path / "s", {("2024-02-15", "run1"): xy})
    before = (root / "store.json").read_text()

    def runs():
        yield RunData(scan_rows("2024-06-01", "run1", xy), [cloud_at(p, 0) for p in xy])
        raise KeyboardInterrupt  # killed while the second run is being read

    with pytest.raises(KeyboardInterrupt):
        write_store(root, "tempo-vine", runs())
    assert (root / "store.json").read_text() == before
    assert DatasetStore.open(root).table["campaign"].unique().tolist() == ["2024-02-15"]


@pytest.mark.parametrize("setup, message", [
    (lambda p: None, "does not exist"),
    (lambda p: p.mkdir(), "is empty"),
    (lambda p: (p.mkdir(), (p / "x.txt").write_text("x")), "is not a dataset store"),
    (lambda p: (p.mkdir(), (p / "store.json").write_text("{")), "unreadable"),
])
def test_bad_store_folders_get_clear_errors(tmp_path, setup, message):
    path = tmp_path / "data"
    setup(path)
    with pytest.raises(DataError, match=message):
        DatasetStore.open(path)


def test_a_store_of_another_dataset_is_not_mixed_in(tmp_path):
    root = make_store(tmp_path / "s", {("2024-02-15", "run1"): np.array([[1.0, 2.0]])})
    rows = scan_rows("2022-03-01", "run1", np.array([[1.0, 2.0]]), sensor="ouster")
    with pytest.raises(DataError, match="holds dataset 'tempo-vine', not 'blt'"):
        write_store(root, "blt", [RunData(rows, [np.ones((3, 4), np.float32)])])
    meta = json.loads((root / "store.json").read_text())
    assert meta["dataset"] == "tempo-vine"
