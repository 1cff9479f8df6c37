"""Benchmarks (`vinebench bench NAME`): each module here has `register(subparsers)`."""

MODULES = (
    "vinebench.bench.retrieval",
    "vinebench.bench.evaluation",
    "vinebench.bench.embed",
    "vinebench.bench.synth",
    "vinebench.bench.ingest",
    "vinebench.bench.latency",
    "vinebench.bench.engine",
    "vinebench.bench.verify",
    "vinebench.bench.train",
)
