"""What an ingest reports: per input what was read, kept and dropped, and the summary tables."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from vinebench.data.gnss import Drops
from vinebench.errors import DataError


@dataclass
class SourceReport:
    """What happened to one input."""

    input: str
    storage: str = ""
    run: str = ""
    names: dict = field(default_factory=dict)
    lidar_topic: str = ""
    gnss_topic: str = ""
    time_base: str = ""
    scans_read: int = 0
    scans_kept: int = 0
    fixes_read: int = 0
    fixes_used: int = 0
    points_kept: int = 0
    drops: Drops = field(default_factory=Drops)
    error: str | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["drops"] = [{"what": w, "reason": r, "count": c} for (w, r), c in self.drops.counts.items()]
        return d


@dataclass
class IngestReport:
    store: str
    dataset: str
    sensor: str
    step: float
    sources: list[SourceReport] = field(default_factory=list)
    scans_in_store: int = 0
    fingerprint: str = ""
    seconds: float = 0.0
    strays: list[str] = field(default_factory=list)  # what the store's clean-up left, one phrase each

    @property
    def ingested(self) -> list[SourceReport]:
        return [s for s in self.sources if s.error is None and s.scans_kept]

    @property
    def skipped(self) -> list[SourceReport]:
        return [s for s in self.sources if s.error is not None]

    def to_dict(self) -> dict:
        return {"store": self.store, "dataset": self.dataset, "sensor": self.sensor,
                "step_m": self.step, "runs": len(self.ingested),
                "scans_read": sum(s.scans_read for s in self.ingested),
                "scans_kept": sum(s.scans_kept for s in self.ingested),
                "skipped": len(self.skipped), "scans_in_store": self.scans_in_store,
                "fingerprint": self.fingerprint, "seconds": round(self.seconds, 3),
                "strays": list(self.strays), "inputs": [s.to_dict() for s in self.sources]}


class IngestFailed(DataError):
    """Nothing could be ingested; `report` says what happened to each input."""

    def __init__(self, message: str, report: IngestReport):
        super().__init__(message)
        self.report = report


def short_name(name: str) -> str:
    """An input's file or folder name, for progress bars and tables."""
    return Path(name.split(" (+")[0]).name or name


def summary_text(report: IngestReport) -> str:
    """The tables printed at the end of `vinebench data ingest`."""
    from tabulate import tabulate

    lines = []
    ok = report.ingested
    lines.append(f"ingested {len(ok)} run(s), {sum(s.scans_kept for s in ok)} scans kept of "
                 f"{sum(s.scans_read for s in ok)} read, into {report.store} ({report.dataset}, "
                 f"{report.sensor}, one scan every {report.step:g} m); the store holds "
                 f"{report.scans_in_store} scans")
    if report.sources:
        rows = [{"input": s.input, "storage": s.storage, "run": s.run or "-",
                 "lidar topic": s.lidar_topic, "gnss topic": s.gnss_topic,
                 "scans read": s.scans_read, "scans kept": s.scans_kept,
                 "fixes read": s.fixes_read, "fixes used": s.fixes_used,
                 "time base": s.time_base, "status": "ok" if s.error is None else "skipped"}
                for s in report.sources]
        lines += ["", tabulate(rows, headers="keys")]
    drops = [{"input": short_name(s.input), "dropped": w, "why": r, "count": c}
             for s in report.sources if s.error is None for (w, r), c in s.drops.counts.items()]
    if drops:
        lines += ["", tabulate(drops, headers="keys")]
    if report.skipped:
        lines += ["", tabulate([{"skipped": s.input, "why": s.error} for s in report.skipped],
                               headers="keys")]
    if report.strays:
        lines += ["", f"note: the store was written; its clean-up left {len(report.strays)} entry(s) "
                      f"of {report.store} alone: " + "; ".join(report.strays)]
    return "\n".join(lines)

