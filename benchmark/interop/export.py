"""`vinebench export`: a protocol's cells on a dataset store, in the layouts of the LPR ecosystem.

`export_pnv` writes a new folder, whole or not at all (built in a temporary sibling and renamed):

    README.md        which repository reads which file, how the sets map to vinebench's pairs
    manifest.json    the protocol, the data, and each cell's sets, pairs and files
    scan_ids.txt     the scans the pairs use, one id a line: the rows of a plain descriptor array
    clouds/pnv/<run>/<scan id>.bin   4,096 x 3 float64 in [-1, 1] (PointNetVLAD's input)
    clouds/raw/<run>/<scan id>.bin   N x 4 float32 x, y, z, intensity in the sensor frame
    <cell>/training_queries_pnv.pickle       PointNetVLAD training tuples (clouds/pnv)
    <cell>/training_queries_minkloc.pickle   MinkLoc3Dv2 TrainingTuples (clouds/raw)
    <cell>/{pnv,minkloc}_evaluation_{database,query}.pickle   the evaluation sets

Every pickle holds plain Python values (and, in the MinkLoc3Dv2 tuples, numpy arrays that any
numpy loads), written by vinebench.interop.pickling. The output depends only on the protocol and
the store: exporting twice gives the same bytes.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vinebench.atomic import atomic_write_text, check_new_folder, check_writable, new_folder
from vinebench.data.clouds import clean_cloud
from vinebench.data.store import RUN_KEY_COLUMNS, DatasetStore, run_key
from vinebench.errors import DataError, FileSystemError, file_system_error
from vinebench.eval.evaluate import needed_rows
from vinebench.interop.evalsets import EvaluationSets, evaluation_sets
from vinebench.interop.pickling import AsList, Foreign, PickleStream
from vinebench.interop.tuples import TrainingTuples, training_tuples
from vinebench.methods.pointnetvlad import SAMPLING
from vinebench.methods.pointsample import PointSampling
from vinebench.progress import progress_bar

if TYPE_CHECKING:
    import pandas as pd

    from vinebench.protocols.base import Protocol, Split

FORMATS = ("pnv", "ids")
EXPORT_VERSION = 1
CLOUDS = {"pnv": "clouds/pnv", "raw": "clouds/raw"}
SCAN_IDS = "scan_ids.txt"
MANIFEST = "manifest.json"
PNV_TRAINING = "training_queries_pnv.pickle"
MINKLOC_TRAINING = "training_queries_minkloc.pickle"
MINKLOC_TUPLE = ("datasets.base_datasets", "TrainingTuple")  # the class MinkLoc3Dv2 unpickles
EVALUATION_CLOUDS = {"pnv": "pnv", "minkloc": "raw"}  # evaluation file prefix -> clouds they name
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def evaluation_files(prefix: str) -> tuple[str, str]:
    """(database sets, query sets) file names of a cell's evaluation sets (prefix pnv or minkloc)."""
    return f"{prefix}_evaluation_database.pickle", f"{prefix}_evaluation_query.pickle"


def evaluated_scan_ids(table: pd.DataFrame, splits: list[Split]) -> list[str]:
    """The scan ids the protocol's pairs search or query, in table order: the order of a plain
    descriptor array for `precomputed`, and of `vinebench export --format ids`."""
    return table["scan_id"].to_numpy()[needed_rows(splits)].tolist()


def check_target(out: Path, fmt: str) -> None:
    """Refuse, before any work, an --out that the export cannot be written to: for `pnv` a file
    or a folder with something in it, for `ids` a file that exists."""
    out = Path(out)
    if fmt == "pnv":
        check_writable(check_new_folder(out, "--out"), "--out")
    elif out.exists():
        raise FileSystemError(f"--out {out} exists: pass a new file name")
    else:
        check_writable(out.parent, "--out's folder")


def export_ids(out: Path, ids: list[str]) -> None:
    """`--format ids`: the ids as a new text file, one a line."""
    check_target(out, "ids")
    atomic_write_text(Path(out), ids_text(ids))


def ids_text(ids: list[str]) -> str:
    return "".join(f"{sid}\n" for sid in ids)


@dataclass(frozen=True)
class ExportSummary:
    out: Path
    cells: int
    scans: int


def export_pnv(protocol: Protocol, store: DatasetStore, out: Path, quiet: bool = False) -> ExportSummary:
    """`--format pnv`: the folder described in the module doc."""
    out = Path(out)
    table = protocol.select(store.table)
    splits = protocol.splits(table)
    paths = _cloud_paths(table)
    folders = _cell_folders([s.label for s in splits])
    try:
        scans = _export_into(out, protocol, store, table, splits, paths, folders, quiet)
    except OSError as exc:
        raise file_system_error(exc, "write the export", out) from None
    return ExportSummary(out, len(splits), scans)


def _export_into(out: Path, protocol: Protocol, store: DatasetStore, table: pd.DataFrame,
                 splits: list[Split], paths: dict[str, np.ndarray], folders: list[str],
                 quiet: bool) -> int:
    from vinebench.interop.readme import readme
    from vinebench.embedding import store_rows

    with new_folder(out, f".{out.name}.export-", "--out") as tmp:
        cells = []
        for split, folder in zip(splits, folders):
            (tmp / folder).mkdir()
            cells.append(_write_cell(tmp / folder, table, split, paths))
        rows = np.unique(np.concatenate([needed_rows(splits), *[s.train for s in splits]]))
        _write_clouds(tmp, store, table, rows, store_rows(store, table["scan_id"].to_numpy()[rows]),
                      paths, quiet)
        ids = evaluated_scan_ids(table, splits)
        (tmp / SCAN_IDS).write_text(ids_text(ids))
        manifest = _manifest(protocol, store, cells, folders, len(rows), len(ids))
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, allow_nan=False) + "\n")
        (tmp / "README.md").write_text(readme(manifest))
    return int(len(rows))


def _cloud_paths(table: pd.DataFrame) -> dict[str, np.ndarray]:
    """Per table row, the path of its cloud in each variant, relative to the export folder."""
    for sid in table["scan_id"]:
        if not _SAFE_NAME.fullmatch(sid):
            raise DataError(f"scan id {sid!r} cannot name a file: only letters, digits, '.', '_' "
                            "and '-' can; re-ingest the store")
    runs = [run_key(*key) for key in table[list(RUN_KEY_COLUMNS)].itertuples(index=False)]
    return {variant: np.array([f"{folder}/{run}/{sid}.bin"
                               for run, sid in zip(runs, table["scan_id"])], dtype=object)
            for variant, folder in CLOUDS.items()}


def _cell_folders(labels: list[str]) -> list[str]:
    """A folder name for each cell label (letters, digits, '.', '_', '-'), distinct, and none
    the name of the clouds' folder."""
    names: list[str] = []
    taken = {CLOUDS["pnv"].split("/")[0]}
    for label in labels:
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", label.replace("->", "_to_")).strip("._-") or "cell"
        base, n = name, 2
        while name in taken:
            name, n = f"{base}_{n}", n + 1
        taken.add(name)
        names.append(name)
    return names


def _write_cell(folder: Path, table: pd.DataFrame, split: Split, paths: dict[str, np.ndarray]) -> dict:
    train = split.train
    east_north = table[["easting", "northing"]].to_numpy(np.float64)
    tuples = training_tuples(east_north[train], split.tuple_radii)
    _write_pnv_training(folder / PNV_TRAINING, tuples, paths["pnv"][train], east_north[train])
    micros = np.round(table["timestamp"].to_numpy(np.float64)[train] * 1e6).astype(np.int64)
    _write_minkloc_training(folder / MINKLOC_TRAINING, tuples, paths["raw"][train],
                            east_north[train], micros)
    sets = evaluation_sets(table, split)
    for prefix, clouds in EVALUATION_CLOUDS.items():
        database_file, query_file = evaluation_files(prefix)
        _write_evaluation_sets(folder / database_file, folder / query_file, sets, paths[clouds],
                               east_north)
    return {"label": split.label, "train": int(len(train)),
            "positive_radius": split.positive_radius, "tuple_radii": list(split.tuple_radii),
            "databases": [int(len(rows)) for rows in sets.databases],
            "query_sets": [int(len(rows)) for rows in sets.query_sets],
            "pairs": [{"label": p.label, "database": p.database, "queries": p.queries}
                      for p in sets.pairs],
            "pnv_all_pairs": sets.all_pairs}


def _write_pnv_training(path: Path, tuples: TrainingTuples, clouds: np.ndarray,
                        east_north: np.ndarray) -> None:
    """{i: {query, positives, negatives, northing, easting}}, as PointNetVLAD's get_queries_dict
    reads it."""
    with open(path, "wb") as f:
        stream = PickleStream(f)
        with stream.dict() as put:
            for i in range(len(tuples)):
                put(i, {"query": clouds[i], "positives": AsList(tuples.positives[i]),
                        "negatives": AsList(tuples.negatives(i)),
                        "northing": east_north[i, 1], "easting": east_north[i, 0]})
        stream.close()


def _write_minkloc_training(path: Path, tuples: TrainingTuples, clouds: np.ndarray,
                            east_north: np.ndarray, micros: np.ndarray) -> None:
    """{i: TrainingTuple(id, timestamp, rel_scan_filepath, positives, non_negatives, position)},
    as MinkLoc3Dv2's TrainingDataset reads it (position: northing, easting)."""
    with open(path, "wb") as f:
        stream = PickleStream(f)
        with stream.dict() as put:
            for i in range(len(tuples)):
                put(i, Foreign(*MINKLOC_TUPLE, {
                    "id": i, "timestamp": int(micros[i]), "rel_scan_filepath": clouds[i],
                    "positives": tuples.positives[i], "non_negatives": tuples.non_negatives[i],
                    "position": east_north[i, ::-1].copy()}))
        stream.close()


def _write_evaluation_sets(database_path: Path, query_path: Path, sets: EvaluationSets,
                           clouds: np.ndarray, east_north: np.ndarray) -> None:
    """[{k: {query, northing, easting}}] per database and [{k: {query, northing, easting,
    i: [true matches in database i]}}] per query set, as PointNetVLAD's get_sets_dict reads them."""
    def entry(row: int) -> dict:
        return {"query": clouds[row], "northing": east_north[row, 1], "easting": east_north[row, 0]}

    with open(database_path, "wb") as f:
        stream = PickleStream(f)
        stream.write([{k: entry(row) for k, row in enumerate(rows)} for rows in sets.databases])
        stream.close()
    paired = {j: [p.database for p in sets.pairs if p.queries == j]
              for j in range(len(sets.query_sets))}
    with open(query_path, "wb") as f:
        stream = PickleStream(f)
        with stream.list() as append:
            for j, rows in enumerate(sets.query_sets):
                append({k: {**entry(row), **{i: AsList(sets.matches[i, j][k]) for i in paired[j]}}
                        for k, row in enumerate(rows)})
        stream.close()


def _write_clouds(root: Path, store: DatasetStore, table: pd.DataFrame, rows: np.ndarray,
                  store_row: np.ndarray, paths: dict[str, np.ndarray], quiet: bool) -> None:
    """Both variants of the clouds of table rows `rows`: the points the runner gives a method
    (NaN and infinite points dropped), and PointNetVLAD's 4,096-point input of them."""
    sampling = PointSampling.from_config(SAMPLING)
    for folder in {str(Path(paths[v][row]).parent) for v in CLOUDS for row in rows}:
        (root / folder).mkdir(parents=True, exist_ok=True)
    ids = table["scan_id"].to_numpy()
    with progress_bar(len(rows), "exporting clouds", quiet, unit="scan") as advance:
        for row, srow in zip(rows, store_row):
            where = f"scan {ids[row]} of {store.root}"
            cloud, _ = clean_cloud(store.cloud(int(srow)), where)
            try:
                points = sampling(cloud)
            except DataError as exc:
                raise DataError(f"{where}: {exc}") from None
            points.astype("<f8").tofile(root / paths["pnv"][row])
            cloud.astype("<f4").tofile(root / paths["raw"][row])
            advance(1)


def _manifest(protocol: Protocol, store: DatasetStore, cells: list[dict], folders: list[str],
              scans: int, evaluated: int) -> dict:
    from vinebench import __version__

    pnv_db, pnv_q = evaluation_files("pnv")
    mink_db, mink_q = evaluation_files("minkloc")
    return {
        "format": "vinebench-pnv-export", "version": EXPORT_VERSION, "vinebench": __version__,
        "protocol": {"name": protocol.name, "kind": protocol.kind, "hash": protocol.hash(),
                     "config": protocol.config()},
        "dataset": {"name": store.dataset, "fingerprint": store.fingerprint,
                    "synthetic": store.synthetic, "store": str(store.root)},
        "scans": scans, "scan_ids": {"file": SCAN_IDS, "count": evaluated},
        "clouds": {
            "pnv": {"folder": CLOUDS["pnv"], "dtype": "<f8", "shape": [SAMPLING["points"], 3],
                    "columns": ["x", "y", "z"], "sampling": SAMPLING},
            "raw": {"folder": CLOUDS["raw"], "dtype": "<f4", "shape": [None, 4],
                    "columns": ["x", "y", "z", "intensity"]},
        },
        "cells": [{**cell, "folder": folder,
                   "files": {"training_pnv": f"{folder}/{PNV_TRAINING}",
                             "training_minkloc": f"{folder}/{MINKLOC_TRAINING}",
                             "pnv_database": f"{folder}/{pnv_db}", "pnv_query": f"{folder}/{pnv_q}",
                             "minkloc_database": f"{folder}/{mink_db}",
                             "minkloc_query": f"{folder}/{mink_q}"}}
                  for cell, folder in zip(cells, folders)],
    }
