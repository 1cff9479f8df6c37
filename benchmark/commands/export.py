"""`vinebench export --protocol P --format pnv|ids --out PATH`: a protocol's cells for other code."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    from vinebench.options import add_data_options

    p = sub.add_parser("export", help="write a protocol's cells in the layouts of PointNetVLAD and "
                                      "MinkLoc3Dv2, or the scan ids a descriptor array follows")
    p.add_argument("--protocol", required=True, help="protocol name (see `vinebench list protocols`)")
    add_data_options(p)
    p.add_argument("--format", required=True, choices=("pnv", "ids"),
                   help="pnv: training tuples, evaluation sets and clouds in a new folder; ids: "
                        "the scan ids of a plain descriptor array, one a line, in a new file")
    p.add_argument("--out", type=Path, required=True,
                   help="pnv: a new or empty folder; ids: a new text file")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=main)


def main(args) -> int:
    from vinebench.interop.export import check_target, evaluated_scan_ids, export_ids, export_pnv
    from vinebench.registry import protocol
    from vinebench.runner import open_data
    from vinebench.synth.presets import preset

    proto = protocol(args.protocol)
    check_target(args.out, args.format)
    store = open_data(args.data, proto.dataset, preset(args.preset), sensor=proto.sensor)
    if args.format == "ids":
        table = proto.select(store.table)
        ids = evaluated_scan_ids(table, proto.splits(table))
        export_ids(args.out, ids)
        print(f"{len(ids)} scan ids of {proto.name} on {store.root}: {args.out}")
        return 0
    summary = export_pnv(proto, store, args.out, args.quiet)
    print(f"{proto.name} on {store.root}: {summary.cells} cell(s), {summary.scans} scans, "
          f"exported to {summary.out} (its README.md says which code reads which file)")
    return 0
