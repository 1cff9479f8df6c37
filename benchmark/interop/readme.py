"""The README.md of an exported folder, from its manifest."""

from __future__ import annotations

from tabulate import tabulate

_TEMPLATE = """\
# {protocol} on {dataset}: exported by vinebench {version}

Protocol `{protocol}` ({kind}) on the {dataset} store `{store}` (fingerprint
`{fingerprint}`{synthetic}): {cells} cell(s), {scans} scans. Every path inside the pickles is
relative to this folder: set it as PointNetVLAD's `BASE_PATH` or MinkLoc3Dv2's `dataset_folder`.

## Files and the code that reads them

| file | what it holds | read by |
|---|---|---|
| `clouds/pnv/<run>/<scan id>.bin` | {points:,} x 3 float64 (x, y, z), zero-mean, scaled into [-1, 1] | PointNetVLAD `load_pc_file` (loading_pointclouds.py); MinkLoc3Dv2 `PNVPointCloudLoader` (datasets/pointnetvlad/pnv_raw.py) |
| `clouds/raw/<run>/<scan id>.bin` | N x 4 float32 (x, y, z, intensity), sensor frame, metres, KITTI's layout | the sparse-convolution methods (MinkLoc3Dv2, MinkUNeXt, MinkUNeXt-VINE) through the loader below |
| `<cell>/training_queries_pnv.pickle` | `{{i: {{query, positives, negatives, northing, easting}}}}` on clouds/pnv | PointNetVLAD `get_queries_dict` (train_pointnetvlad.py) |
| `<cell>/training_queries_minkloc.pickle` | `{{i: TrainingTuple(id, timestamp, rel_scan_filepath, positives, non_negatives, position)}}` on clouds/raw | MinkLoc3Dv2 `TrainingDataset` (datasets/base_datasets.py) and the repositories built on it |
| `<cell>/pnv_evaluation_database.pickle`, `<cell>/pnv_evaluation_query.pickle` | the evaluation sets on clouds/pnv | PointNetVLAD `get_sets_dict` (evaluate.py); MinkLoc3Dv2 eval/pnv_evaluate.py |
| `<cell>/minkloc_evaluation_database.pickle`, `<cell>/minkloc_evaluation_query.pickle` | the same sets on clouds/raw | MinkUNeXt-VINE pnv_evaluate.py, and any evaluator of raw scans |
| `scan_ids.txt` | the {evaluated} scans the cells' pairs use, one id a line | `vinebench run --method precomputed` (the row order of a plain array) |
| `manifest.json` | the protocol, the data, and each cell's sets, pairs and files | scripts |

Training tuples number a cell's training scans from 0. A scan's positives are the other training
scans strictly closer than the cell's positive tuple radius, its non-negatives the training scans
strictly closer than the non-negative radius (itself included), its negatives (PointNetVLAD) all
the others; the radii are the protocol's: {radii}. MinkLoc3Dv2's `position` is (northing,
easting) in metres, `timestamp` the scan's time in microseconds, `positives` and `non_negatives`
sorted int64 arrays.

The pickles load with Python 3 and any numpy (1.x or 2.x). The MinkLoc3Dv2 pickles unpickle into
its class `datasets.base_datasets.TrainingTuple`: load them where that module imports (from the
repository's root). A MinkLoc3Dv2 loader for the raw clouds:

```python
class VinebenchRawLoader(PointCloudLoader):
    def set_properties(self):
        self.remove_zero_points = True
        self.remove_ground_plane = False
        self.ground_plane_level = None

    def read_pc(self, file_pathname):
        return np.fromfile(file_pathname, dtype=np.float32).reshape(-1, 4)[:, :3]
```

## Evaluation sets and vinebench's pairs

`database_sets[i]` is `{{k: {{query, northing, easting}}}}`. Each entry `query_sets[j][k]` holds
the same three keys and, for every database `i` that vinebench pairs with query set `j`, the key
`i`: the indices into `database_sets[i]` of the scans within {positive} m (inclusive) of query `k`.
vinebench scores exactly those (database `i`, query set `j`) pairs, each once: it skips the
queries without a true match and averages Recall@N, Recall@1% and MRR over the pairs, unweighted.

PointNetVLAD's and MinkLoc3Dv2's evaluations loop over every (m, n) with m != n below
`len(query_sets)`, database m against query set n. That loop scores exactly vinebench's pairs
where a cell's `pnv_all_pairs` is true in manifest.json: the zone protocols when every run passes
through a test zone, where database i and query set i are the same run. Elsewhere (the one pair of
a run2-held-out, one-in-one-out or seasonal cell; a zone cell with a run outside every zone), the
all-pairs loop compares other sets or fails: loop over the cell's pairs instead, the (m, n) for
which `m in query_sets[n][0]`, also listed in manifest.json.

{table}

## Scoring descriptors computed elsewhere

Compute one descriptor for each scan of `scan_ids.txt` (its cloud files are named `<scan id>.bin`)
and score them with the same evaluation code as every other number of vinebench:

```
vinebench run --method precomputed --descriptors FILE --similarity euclidean|cosine \\
    --protocol {protocol} --data {store}
```

FILE is a `.npy` array (one row per line of `scan_ids.txt`, in that order), or a `.npz` / `.h5`
file with the arrays `ids` and `descriptors`, or with one 1-D array per scan named by its scan id.
"""


def readme(manifest: dict) -> str:
    ds, proto = manifest["dataset"], manifest["protocol"]
    rows = [{"cell": c["label"], "folder": c["folder"], "training scans": c["train"],
             "databases": len(c["databases"]), "query sets": len(c["query_sets"]),
             "pairs": len(c["pairs"]), "all-pairs loop": "yes" if c["pnv_all_pairs"] else "no"}
            for c in manifest["cells"]]
    radii = sorted({tuple(c["tuple_radii"]) for c in manifest["cells"]})
    positive = sorted({c["positive_radius"] for c in manifest["cells"]})
    return _TEMPLATE.format(
        protocol=proto["name"], kind=proto["kind"], dataset=ds["name"], store=ds["store"],
        fingerprint=ds["fingerprint"], synthetic=", a synthetic twin" if ds["synthetic"] else "",
        version=manifest["vinebench"], cells=len(rows), scans=manifest["scans"],
        evaluated=manifest["scan_ids"]["count"], points=manifest["clouds"]["pnv"]["shape"][0],
        radii="; ".join(f"{p:g} m and {n:g} m" for p, n in radii),
        positive=" / ".join(f"{r:g}" for r in positive),
        table=tabulate(rows, headers="keys", tablefmt="github"))
