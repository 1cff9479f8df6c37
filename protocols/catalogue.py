"""The named protocols: short declarative entries (constants from docs/reference.md sections 4-5)."""

from __future__ import annotations

from vinebench.protocols.alternating import OneInOneOutProtocol, SeasonalProtocol
from vinebench.protocols.base import Protocol
from vinebench.protocols.heldout import RunHeldOutProtocol
from vinebench.protocols.zones import ZoneProtocol
from vinebench.sites import (BLT_ZONE_CENTRES, BLT_ZONE_HALF_WIDTH, TEMPO_ZONE_CENTRES,
                             TEMPO_ZONE_HALF_WIDTH)

SEASON_MONTHS = tuple((m, (m,)) for m in ("february", "march", "may", "june_last", "september"))
SEASON_PACKAGES = (
    ("early", ("february", "march", "april")),
    ("mid", ("may", "june")),
    ("late", ("july", "august", "september")),
)
TEMPO_SENSORS = {"livox": "Livox MID360", "velo": "Velodyne VLP-16"}
_SENSOR_NAME = {"livox": "livox", "velo": "velodyne"}


def _tempo(short: str) -> tuple[Protocol, ...]:
    sensor, label = _SENSOR_NAME[short], TEMPO_SENSORS[short]
    common = {"dataset": "tempo-vine", "sensor": sensor}
    return (
        ZoneProtocol(name=f"tempo_{short}_zones", **common, centres=TEMPO_ZONE_CENTRES,
                     half_width=TEMPO_ZONE_HALF_WIDTH,
                     description=f"TEMPO-VINE {label}: test zones as queries, one database per run"),
        RunHeldOutProtocol(name=f"tempo_{short}_run2", **common,
                           description=f"TEMPO-VINE {label}, February: run2 queries, run1 (+run3) database"),
        RunHeldOutProtocol(name=f"tempo_{short}_run2_months", **common,
                           test_campaigns=("february", "may", "june_last"),
                           description=f"TEMPO-VINE {label}: trained on February, run2 held out in "
                                       "February, May and the last June"),
        OneInOneOutProtocol(name=f"tempo_{short}_oioo", **common,
                            description=f"TEMPO-VINE {label}: alternate scans train / query, per campaign"),
        SeasonalProtocol(name=f"tempo_{short}_months", **common, groups=SEASON_MONTHS,
                         description=f"TEMPO-VINE {label}: 5 x 5 months, train on one, query each"),
        SeasonalProtocol(name=f"tempo_{short}_packages", **common, groups=SEASON_PACKAGES,
                         description=f"TEMPO-VINE {label}: 3 x 3 packages Early / Mid / Late"),
    )


PROTOCOLS: tuple[Protocol, ...] = (
    *_tempo("livox"),
    *_tempo("velo"),
    ZoneProtocol(name="blt_zones", dataset="blt", sensor="ouster", centres=BLT_ZONE_CENTRES,
                 half_width=BLT_ZONE_HALF_WIDTH,
                 description="BLT Ktima Ouster OS1-16: test zones as queries, one database per run"),
    OneInOneOutProtocol(name="blt_oioo", dataset="blt", sensor="ouster",
                        description="BLT Ktima Ouster OS1-16: alternate scans train / query, per campaign"),
)

ENTRIES: dict[str, str] = {}
for _protocol in PROTOCOLS:
    globals()[_protocol.name] = _protocol
    ENTRIES[_protocol.name] = f"{__name__}:{_protocol.name}"
