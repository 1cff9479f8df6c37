"""`vinebench protocols describe NAME [--data STORE] [--json]`."""

from __future__ import annotations

import json


def register(sub) -> None:
    from vinebench.options import add_data_options

    parser = sub.add_parser("protocols", help="inspect protocols")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = actions.add_parser("describe", help="each cell of a protocol with its scan counts, radii and zones")
    p.add_argument("name")
    add_data_options(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=describe_main)


def describe_main(args) -> int:
    from tabulate import tabulate

    from vinebench.protocols.describe import describe, describe_rows
    from vinebench.registry import protocol
    from vinebench.runner import open_data
    from vinebench.synth.presets import preset

    proto = protocol(args.name)
    store = open_data(args.data, proto.dataset, preset(args.preset), sensor=proto.sensor)
    doc = describe(proto, proto.select(store.table))
    doc["data"] = {"store": str(store.root), "fingerprint": store.fingerprint, "synthetic": store.synthetic}
    if args.json:
        print(json.dumps(doc, indent=2, allow_nan=False))
        return 0
    print(f"{proto.name} ({proto.kind}): {proto.description}")
    cfg = doc["config"]
    if "centres" in cfg:
        print(f"zones: {cfg['shape']}s of half-width {cfg['half_width']:g} m around "
              + "; ".join(f"({e:.1f}, {n:.1f})" for e, n in cfg["centres"]))
    print(f"data: {store.root} ({doc['scans']} {proto.dataset} scans"
          f"{', synthetic' if store.synthetic else ''})")
    print(tabulate(describe_rows(doc), headers="keys", floatfmt=".1f", missingval="-"))
    return 0
