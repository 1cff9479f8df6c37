"""`vinebench list methods|protocols [--json]`."""

from __future__ import annotations

import json


def register(sub) -> None:
    parser = sub.add_parser("list", help="list registered methods or protocols")
    parser.add_argument("what", choices=["methods", "protocols"])
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.set_defaults(func=run)


def method_rows() -> list[dict]:
    from vinebench.errors import VinebenchError
    from vinebench.registry import methods, resolve_method

    rows = []
    for name in methods.names():
        try:
            entry = resolve_method(name).entry
        except VinebenchError as exc:  # a broken plugin must not hide the others
            rows.append({"name": name, "kind": "unavailable", "dim": None, "similarity": None,
                         "params": None, "variants": [], "description": str(exc)})
            continue
        meta = entry.meta
        rows.append({"name": name, "kind": meta.kind, "dim": meta.dim, "similarity": meta.similarity,
                     "params": meta.params, "variants": sorted(entry.variants),
                     "description": meta.description})
    return rows


def protocol_rows() -> list[dict]:
    from vinebench.errors import VinebenchError
    from vinebench.registry import protocol, protocols

    rows = []
    for name in protocols.names():
        try:
            p = protocol(name)
        except VinebenchError as exc:
            rows.append({"name": name, "kind": "unavailable", "dataset": None, "sensor": None,
                         "description": str(exc)})
            continue
        rows.append({"name": name, "kind": p.kind, "dataset": p.dataset, "sensor": p.sensor,
                     "description": p.description})
    return rows


def run(args) -> int:
    from tabulate import tabulate

    rows = method_rows() if args.what == "methods" else protocol_rows()
    if args.json:
        print(json.dumps(rows, indent=2, allow_nan=False))
        return 0
    table = [{**r, "variants": ", ".join(r["variants"])} if "variants" in r else r for r in rows]
    if args.what == "methods":
        table = [{**r, "params": "-" if r["params"] is None else f"{r['params']:,}"} for r in table]
    print(tabulate(table, headers="keys"))
    return 0
