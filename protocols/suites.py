"""Suites: named grids of (method variant x protocol) that regenerate one paper table each.

A suite may also run each cell with several training seeds (`seeds`: the records of other seeds
than the recipe's sit beside the cell's, `<method>-seed<S>.json`) or at several training budgets
(`budgets`: multiples of the recipe's epochs; 1 is the cell's own record, k > 1 continues the
recipe's schedule to k times its epochs, `<method>-epochs<N>.json`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    paper_table: str
    methods: tuple[str, ...]
    protocols: tuple[str, ...]
    seeds: tuple[int, ...] = ()    # training seeds (empty: the recipe's, or the command's --seed)
    budgets: tuple[int, ...] = ()  # multiples of the recipe's epochs (empty: the recipe's)

    def cells(self) -> list[tuple[str, str]]:
        return [(m, p) for p in self.protocols for m in self.methods]


HEADLINE = ("minkunext_vine", "minkunext")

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
    Suite("paper_prefixes", "MinkUNeXt-VINE's Matryoshka prefixes (64, 128, 192 of one descriptor), "
          "trained on February, run2 held out in February, May and the last June",
          "table_dimensionality.csv", ("minkunext_vine",), ("tempo_livox_run2_months",)),
    Suite("seed_spread", "the headline pair with three training seeds each (42 is the backbone "
          "cell's)", "table_backbones.csv", HEADLINE, ("blt_zones", "tempo_livox_zones"),
          seeds=(42, 7, 1234)),
    Suite("budget_blt", "the headline pair on BLT at 1, 2 and 4 times the recipe's epochs, each "
          "continued from the shorter one", "table_backbones.csv", HEADLINE, ("blt_zones",),
          budgets=(1, 2, 4)),
)}
