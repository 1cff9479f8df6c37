"""A store seen as one sensor's (DatasetStore.for_sensors): the fingerprint, records and row
labels of a sensor's scans do not depend on whether the store also holds another sensor's."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import cloud_at, scan_rows
from vineyard_stores import serpentine
from vinebench import results
from vinebench.data.rows import NO_ROW
from vinebench.data.rows_cache import store_labels
from vinebench.data.store import DatasetStore
from vinebench.data.store_write import RunData, write_store
from vinebench.runner import RunOptions, run

RUNS = {("2024-02-15", "run1"): serpentine(0.0, 2.0),
        ("2024-05-15", "run1"): serpentine(0.0, 2.0, north_first=False),
        ("2024-06-15", "run1"): serpentine(0.0, 2.0) + [0.1, 0.0]}


def write(root, sensors):
    data = []
    for sensor in sensors:
        for j, ((campaign, r), xy) in enumerate(RUNS.items()):
            # the Velodyne drives half a metre off the Livox runs: other rows, other clouds
            at = xy if sensor == "livox" else xy + [0.5, 0.0]
            data.append(RunData(scan_rows(campaign, r, at, sensor),
                                [cloud_at(p, 100 * j + i) for i, p in enumerate(at)]))
    write_store(root, "tempo-vine", data)
    return DatasetStore.open(root)


@pytest.fixture
def stores(tmp_path):
    return write(tmp_path / "livox", ["livox"]), write(tmp_path / "both", ["livox", "velodyne"])


def test_a_sensors_view_has_the_fingerprint_of_a_store_of_that_sensor_alone(stores):
    alone, both = stores
    view = both.for_sensors(["livox"])
    assert both.sensors == ("livox", "velodyne") and view.sensors == ("livox",)
    assert both.fingerprint != alone.fingerprint
    assert view.fingerprint == alone.fingerprint
    assert view.meta["whole_store_fingerprint"] == both.fingerprint
    assert view.table.drop(columns="path").equals(alone.table.drop(columns="path"))
    assert np.array_equal(view.cloud(7), alone.cloud(7))
    # a store of that sensor alone, and a sensor the store lacks, leave it as it is
    assert alone.for_sensors(["livox"]) is alone
    assert both.for_sensors(["ouster"]) is both
    other = both.for_sensors(["velodyne"])
    assert other.fingerprint not in (both.fingerprint, view.fingerprint)
    assert set(other.table["sensor"]) == {"velodyne"}


def test_a_record_keys_its_sensors_scans_only(stores, tmp_path):
    alone, both = stores
    recs = []
    for store in (alone, both):
        out = run(RunOptions(method="random", protocol="tempo_livox_zones", data=store.root,
                             out=tmp_path / store.root.name, quiet=True, say=lambda s: None))
        recs.append(results.load(out.path))
    assert recs[0]["dataset"]["fingerprint"] == recs[1]["dataset"]["fingerprint"] == \
        alone.fingerprint
    assert recs[0]["recall_at"] == recs[1]["recall_at"]
    assert recs[0]["top1_outcomes"] == recs[1]["top1_outcomes"]
    assert recs[0]["strata"] == recs[1]["strata"]


def test_a_sensors_row_labels_are_its_own_runs(stores):
    alone, both = stores
    mine = store_labels(alone)
    whole = store_labels(both)
    assert len({a.sensor for a in whole.axes}) == 2
    livox = whole.for_table(alone.table)
    for name in ("place", "pass_index", "along", "lateral", "heading"):
        assert np.array_equal(getattr(livox, name), getattr(mine, name), equal_nan=True), name
    # the inter-row ids of the Livox scans are theirs alone, offset past no other sensor's
    assert np.array_equal(livox.inter_row, mine.inter_row)
    velo = whole.for_table(both.for_sensors(["velodyne"]).table).inter_row
    assert set(velo[velo != NO_ROW]).isdisjoint(set(mine.inter_row[mine.inter_row != NO_ROW]))
    # the view of the store is labelled as the store of that sensor alone
    view = store_labels(both.for_sensors(["livox"]))
    assert np.array_equal(view.inter_row, mine.inter_row) and np.array_equal(view.place, mine.place)
