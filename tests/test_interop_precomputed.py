"""`vinebench run --method precomputed`: descriptors computed elsewhere, scored by vinebench."""

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from interop_fixtures import interop_store, load_raw_bin
from vinebench.cli import main
from vinebench.errors import DataError, RecordError, VinebenchError
from vinebench.methods.descriptor_files import read_descriptor_file
from vinebench.registry import build_method
from vinebench.runner import RunOptions, run

PROTOCOL = "tempo_livox_zones"
RECORD_NUMBERS = ("recall_at", "recall_at_1pct", "mrr", "queries_evaluated", "queries_skipped",
                  "pairs", "pairs_without_matches", "splits")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A store, its export, and the scan ids the export lists."""
    root = tmp_path_factory.mktemp("precomputed")
    store = interop_store(root / "store")
    assert main(["export", "--protocol", PROTOCOL, "--data", str(store), "--format", "pnv",
                 "--out", str(root / "export"), "--quiet"]) == 0
    ids = (root / "export" / "scan_ids.txt").read_text().splitlines()
    return root, store, ids


def outside_descriptors(export: Path, ids: list[str], method: str) -> np.ndarray:
    """What an external pipeline does: read the exported raw clouds and describe them."""
    manifest = json.loads((export / "manifest.json").read_text())
    folder = export / manifest["clouds"]["raw"]["folder"]
    clouds = [load_raw_bin(next(folder.glob(f"*/{sid}.bin"))) for sid in ids]
    return build_method(method).embed(clouds)


def write(path: Path, layout: str, ids: list[str], desc: np.ndarray) -> Path:
    if layout == "npy":
        np.save(path, desc)
    elif layout == "npz":
        np.savez(path, ids=np.array(ids), descriptors=desc)
    elif layout == "npz-per-scan":
        np.savez(path, **dict(zip(ids, desc)))
    else:
        with h5py.File(path, "w") as f:
            if layout == "h5":
                f["ids"] = ids
                f["descriptors"] = desc
            else:
                for sid, d in zip(ids, desc):
                    f[sid] = d
    return path


SUFFIX = {"npy": ".npy", "npz": ".npz", "npz-per-scan": ".npz", "h5": ".h5", "h5-per-scan": ".h5"}


@pytest.mark.parametrize("method,similarity", [("scan_context", "cosine"), ("random", "euclidean")])
def test_round_trip_gives_the_numbers_of_vinebench_run_in_every_layout(exported, tmp_path, method,
                                                                     similarity):
    root, store, ids = exported
    direct = run(RunOptions(method=method, protocol=PROTOCOL, data=store, out=tmp_path / "direct",
                            quiet=True)).record
    desc = outside_descriptors(root / "export", ids, method)
    for layout, suffix in SUFFIX.items():
        path = write(tmp_path / f"{layout}{suffix}", layout, ids, desc)
        rec = run(RunOptions(method="precomputed", protocol=PROTOCOL, data=store, quiet=True,
                             out=tmp_path / layout, descriptors=path, similarity=similarity)).record
        assert {k: rec[k] for k in RECORD_NUMBERS} == {k: direct[k] for k in RECORD_NUMBERS}, layout
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        assert rec["method"]["kind"] == "external" and rec["method"]["similarity"] == similarity
        assert rec["method"]["descriptors"] == {
            "origin": "external", "file": str(path.absolute()), "sha256": sha,
            "layout": {"npy": "array", "npz": "ids+descriptors", "h5": "ids+descriptors"}.get(
                layout, "per-scan"), "scans": len(ids), "dim": desc.shape[1]}
        assert rec["method"]["config"]["sha256"] == sha and rec["method"]["dim"] == desc.shape[1]
        assert rec["timings"]["scans_from_file"] == len(ids) and rec["timings"]["scans_embedded"] == 0
    assert direct["queries_evaluated"] > 0 and 0 < direct["mrr"] < 1


def test_a_record_is_reused_only_for_the_very_same_file(exported, tmp_path):
    root, store, ids = exported
    desc = np.random.default_rng(0).normal(size=(len(ids), 8)).astype(np.float32)
    path = write(tmp_path / "d.npy", "npy", ids, desc)
    opts = RunOptions(method="precomputed", protocol=PROTOCOL, data=store, out=tmp_path / "out",
                      quiet=True, descriptors=path, similarity="euclidean")
    first = run(opts)
    assert run(opts).reused
    write(path, "npy", ids, desc[::-1].copy())
    with pytest.raises(RecordError, match="other inputs .*another --descriptors file"):
        run(opts)
    again = run(RunOptions(**{**vars(opts), "overwrite": "always"}))
    assert again.record["method"]["descriptors"]["sha256"] != first.record["method"]["descriptors"]["sha256"]


def error_of(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("vinebench: error: ") and err.count("\n") == 1, err
    return err


def test_bad_flags_are_refused_before_any_data_is_opened(tmp_path, monkeypatch, capsys):
    import vinebench.runner

    monkeypatch.setattr(vinebench.runner, "open_data", lambda *a, **k: pytest.fail("data opened"))
    good = write(tmp_path / "d.npy", "npy", ["a"], np.ones((1, 4), np.float32))
    base = ["run", "--protocol", PROTOCOL, "--out", str(tmp_path / "out")]
    pre = [*base, "--method", "precomputed"]
    cases = [
        (pre + ["--similarity", "cosine"], "needs --descriptors FILE"),
        (pre + ["--descriptors", str(good)], "needs --similarity euclidean or cosine"),
        (pre + ["--descriptors", str(tmp_path / "none.npy"), "--similarity", "cosine"], "do not exist"),
        (pre + ["--descriptors", str(tmp_path), "--similarity", "cosine"], "use a .npy, .npz, .h5, .hdf5 file"),
        (pre + ["--descriptors", str(tmp_path / "d.txt"), "--similarity", "cosine"], "use a .npy"),
        ([*base, "--method", "random", "--descriptors", str(good)], "--descriptors is for --method precomputed"),
        ([*base, "--method", "random", "--similarity", "cosine"], "--similarity is for --method precomputed"),
        (pre + ["--descriptors", str(good), "--similarity", "cosine", "--weights", str(good)],
         "'precomputed' is external and takes no --weights"),
    ]
    (tmp_path / "folder.npy").mkdir()
    cases.append((pre + ["--descriptors", str(tmp_path / "folder.npy"), "--similarity", "cosine"],
                  "is not a file"))
    (tmp_path / "bad.npy").write_bytes(b"not an array")
    cases.append((pre + ["--descriptors", str(tmp_path / "bad.npy"), "--similarity", "cosine"],
                  "not a readable .npy array"))
    nan = write(tmp_path / "nan.npz", "npz", ["a", "b"], np.array([[1, 2], [np.nan, 3]], np.float32))
    cases.append((pre + ["--descriptors", str(nan), "--similarity", "cosine"],
                  "the descriptor of scan b holds NaN or infinite values"))
    for argv, message in cases:
        assert message in error_of(capsys, argv), argv
    with pytest.raises(VinebenchError, match="needs --similarity euclidean or cosine, not 'dot'"):
        run(RunOptions(method="precomputed", protocol=PROTOCOL, out=tmp_path / "out",
                       descriptors=good, similarity="dot"))


def test_missing_and_extra_scans_are_named(exported, tmp_path, capsys):
    root, store, ids = exported
    desc = np.arange(len(ids) * 3, dtype=np.float32).reshape(-1, 3)

    def err(name, layout, ids_, desc_):
        path = write(tmp_path / f"{name}{SUFFIX[layout]}", layout, ids_, desc_)
        return error_of(capsys, ["run", "--method", "precomputed", "--descriptors", str(path),
                                 "--similarity", "euclidean", "--protocol", PROTOCOL, "--data",
                                 str(store), "--out", str(tmp_path / name)])

    assert f"have none for scan {ids[2]} (1 of the {len(ids)}" in err(
        "missing", "npz", ids[:2] + ids[3:], np.r_[desc[:2], desc[3:]])
    assert "hold scan ghost, which this run does not evaluate (1 such" in err(
        "extra", "h5", [*ids, "ghost"], np.r_[desc, desc[:1]])
    assert f"scan {ids[-1]} (id {len(ids) - 1} of the list) has none" in err(
        "short", "npy", ids, desc[:-1])
    assert f"row {len(ids)} and after are extra" in err("long", "npy", ids, np.r_[desc, desc[:2]])
    assert not (tmp_path / "missing").exists()


def test_bad_layouts_are_refused_naming_the_first_offender(tmp_path):
    def bad(name, make, message):
        path = tmp_path / name
        make(path)
        with pytest.raises(DataError, match=message):
            read_descriptor_file(path)

    ones = np.ones(4, np.float32)
    bad("dim.npz", lambda p: np.savez(p, a=ones, b=np.ones(5), c=np.ones(3)),
        "scan b has a descriptor of 5 dimensions, the scans before it 4")
    bad("dim.h5", lambda p: write(p, "h5-per-scan", ["a", "b"], [ones, np.ones(3)]),
        "scan b has a descriptor of 3 dimensions")
    bad("shape.npz", lambda p: np.savez(p, ids=np.array(["a", "b"]), descriptors=np.ones((3, 4))),
        r"'descriptors' has shape \(3, 4\), but 2 ids need \(2, dims\)")
    bad("2d.npz", lambda p: np.savez(p, a=np.ones((2, 2))), r"scan a has a descriptor of shape \(2, 2\)")
    bad("flat.npy", lambda p: np.save(p, ones), r"shape \(4,\), not \(scans, dims\)")
    bad("twice.npz", lambda p: np.savez(p, ids=np.array(["a", "a"]), descriptors=np.ones((2, 4))),
        "hold scan a twice")
    bad("inf.h5", lambda p: write(p, "h5", ["a", "b", "c"], np.array([[0.0], [1.0], [np.inf]])),
        "scan c holds NaN or infinite")
    bad("inf.npy", lambda p: np.save(p, np.array([[1.0], [-np.inf]])), "row 1 holds NaN or infinite")
    bad("text.npz", lambda p: np.savez(p, ids=np.array(["a"]), descriptors=np.array([["x"]])),
        "'descriptors' holds <U1 values, not numbers")
    bad("objects.npz", lambda p: np.savez(p, ids=np.array(["a"], dtype=object), descriptors=np.ones((1, 2))),
        "not a readable .npz archive of plain arrays")
    bad("more.npz", lambda p: np.savez(p, ids=np.array(["a"]), descriptors=np.ones((1, 2)), x=ones),
        "must hold the arrays 'ids' and 'descriptors' and nothing else")
    bad("group.h5", lambda p: h5py.File(p, "w").create_group("g").file.close(), "'g' is a group")
    bad("empty.npz", lambda p: np.savez(p), "hold no arrays")
    (tmp_path / "junk.h5").write_bytes(b"junk")
    with pytest.raises(DataError, match="not a readable HDF5 file"):
        read_descriptor_file(tmp_path / "junk.h5")
    path = write(tmp_path / "ok.h5", "h5", ["a", "b"], np.ones((2, 3), np.float64))
    ok = read_descriptor_file(path)
    assert ok.ids == ["a", "b"] and ok.vectors.dtype == np.float32 and ok.layout == "ids+descriptors"
