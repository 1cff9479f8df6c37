"""Picking scans by campaign month and splitting runs into alternating halves."""

from __future__ import annotations

from typing import Literal, TYPE_CHECKING

import numpy as np

from vinebench.errors import DataError
from vinebench.protocols.base import runs_of

if TYPE_CHECKING:
    import pandas as pd

MONTH_NAMES = ("january", "february", "march", "april", "may", "june", "july", "august",
               "september", "october", "november", "december")
Which = Literal["all", "first", "last"]


def month_spec(spec: str) -> tuple[int, Which]:
    """'february' -> (2, 'all'); 'june_last' -> (6, 'last'); 'june_first' -> (6, 'first')."""
    name, _, which = spec.partition("_")
    if name not in MONTH_NAMES or which not in ("", "first", "last"):
        raise ValueError(f"campaign selector {spec!r}: use a month name, optionally _first or _last")
    return MONTH_NAMES.index(name) + 1, (which or "all")  # type: ignore[return-value]


def campaign_rows(table: pd.DataFrame, specs: tuple[str, ...], cell: str) -> np.ndarray:
    """Row positions of the campaigns the selectors name (e.g. ('june_last',)), sorted."""
    picked = []
    for spec in specs:
        month, which = month_spec(spec)
        in_month = table[table["month"] == month]
        campaigns = sorted(in_month["campaign"].unique(), key=lambda c: (in_month.loc[in_month["campaign"] == c, "date"].min(), c))
        if not campaigns:
            have = sorted({MONTH_NAMES[m - 1] for m in table["month"].unique()},
                          key=MONTH_NAMES.index)
            raise DataError(f"cell {cell!r}: the data has no campaign in {MONTH_NAMES[month - 1]} "
                            f"(it has {', '.join(have) or 'none'})")
        if which == "first":
            campaigns = campaigns[:1]
        elif which == "last":
            campaigns = campaigns[-1:]
        picked.append(np.flatnonzero(table["campaign"].isin(campaigns).to_numpy()))
    return np.unique(np.concatenate(picked))


def alternate_halves(table: pd.DataFrame, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(even, odd) scans of each run among `rows`, in time order: the one-in-one-out halves."""
    sub = table.iloc[rows]
    even, odd = [], []
    for _, run_rows in runs_of(sub):
        ordered = rows[run_rows[np.argsort(sub["timestamp"].to_numpy()[run_rows], kind="stable")]]
        even.append(ordered[0::2])
        odd.append(ordered[1::2])
    return np.sort(np.concatenate(even)), np.sort(np.concatenate(odd))
