"""Suites: named grids of (method variant x protocol) that regenerate one paper table each."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    paper_table: str
    methods: tuple[str, ...]
    protocols: tuple[str, ...]

    def cells(self) -> list[tuple[str, str]]:
        return [(m, p) for p in self.protocols for m in self.methods]


SUITES: dict[str, Suite] = {s.name: s for s in (
    Suite("paper_backbones", "the seven LPR pipelines on the three zone-based protocols",
          "table_backbones.csv",
          ("pointnetvlad", "lpdnet", "scan_context", "fpfh", "minkloc3dv2", "minkunext", "minkunext_vine"),
          ("blt_zones", "tempo_velo_zones", "tempo_livox_zones")),
    Suite("paper_dimensionality", "MinkUNeXt at 512 to 16 output dimensions, trained on February, "
          "run2 held out in February, May and the last June", "table_dimensionality.csv",
          ("minkunext", *(f"minkunext+dim{d}" for d in (256, 192, 128, 64, 32, 16))),
          ("tempo_livox_run2_months",)),
    Suite("paper_design", "the design-choice ablations 1-9 on February run2", "table_design_choices.csv",
          (*(f"minkunext+design{i}" for i in range(1, 5)), *(f"minkunext_vine+design{i}" for i in range(5, 10))),
          ("tempo_livox_run2",)),
    Suite("paper_months", "MinkUNeXt-VINE trained on one month, tested on each (5 x 5)",
          "table_seasons_months.csv", ("minkunext_vine",), ("tempo_livox_months",)),
    Suite("paper_packages", "MinkUNeXt-VINE on the Early / Mid / Late packages (3 x 3)",
          "table_seasons_packages.csv", ("minkunext_vine",), ("tempo_livox_packages",)),
)}
