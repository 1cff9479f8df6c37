"""The seed paper's published numbers, read from the package data in paper/ (see its README.md)."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

PAPER = ("Vilella-Cantos et al., \"Low Cost, High Efficiency: LiDAR Place Recognition in Vineyards "
         "with Matryoshka Representation Learning\"")
# The column prefix of each zone protocol in table_backbones.csv.
BACKBONE_PROTOCOLS = {"blt_zones": "blt", "tempo_velo_zones": "tempo_velo",
                      "tempo_livox_zones": "tempo_livox"}
DIMENSIONALITY_CAMPAIGNS = {"february": "feb", "may": "may", "june_last": "june"}


@dataclass(frozen=True)
class Published:
    """A published (Recall@1%, Recall@1), in percent; None where the paper gives none."""

    r1pct: float | None
    r1: float | None


NOT_PUBLISHED = Published(None, None)


@dataclass(frozen=True)
class DesignChoice:
    id: int
    loss: str
    dims: int
    second_descriptor: str
    quantization: str
    normalization: str
    published: Published


@dataclass(frozen=True)
class PublishedLatency:
    method: str
    points_from: int
    points_to: int
    ms: float
    device: str


def _rows(name: str) -> list[dict[str, str]]:
    text = files("vinebench.report").joinpath("paper", name).read_text(encoding="utf-8")
    return list(csv.DictReader(io.StringIO(text)))


def _number(text: str) -> float | None:
    return float(text) if text.strip() else None


def _published(row: dict[str, str], prefix: str = "") -> Published:
    return Published(_number(row[f"{prefix}r1pct"]), _number(row[f"{prefix}r1"]))


@cache
def backbones() -> dict[tuple[str, str], Published]:
    """(method, zone protocol) -> published numbers."""
    return {(row["method"], protocol): _published(row, f"{column}_")
            for row in _rows("table_backbones.csv")
            for protocol, column in BACKBONE_PROTOCOLS.items()}


@cache
def params_millions() -> dict[str, float]:
    return {row["method"]: float(row["params_millions"]) for row in _rows("table_params.csv")}


@cache
def dimensionality() -> dict[tuple[int, str], Published]:
    """(output dimensions, test campaign) -> published numbers of MinkUNeXt."""
    return {(int(row["dims"]), campaign): _published(row, f"{column}_")
            for row in _rows("table_dimensionality.csv")
            for campaign, column in DIMENSIONALITY_CAMPAIGNS.items()}


@cache
def design_choices() -> dict[int, DesignChoice]:
    return {int(row["id"]): DesignChoice(int(row["id"]), row["loss"], int(row["dims"]),
                                         row["second_descriptor"], row["quantization"],
                                         row["normalization"], _published(row))
            for row in _rows("table_design_choices.csv")}


@cache
def seasons(table: str) -> dict[tuple[str, str], Published]:
    """(trained on, tested on) -> published numbers of MinkUNeXt-VINE; `table` is 'months' or
    'packages'."""
    return {(row["train"], row["test"]): _published(row)
            for row in _rows(f"table_seasons_{table}.csv")}


@cache
def latency() -> tuple[PublishedLatency, ...]:
    return tuple(PublishedLatency(row["method"], int(row["points_from"]), int(row["points_to"]),
                                  float(row["ms"]), row["device"]) for row in _rows("latency.csv"))
