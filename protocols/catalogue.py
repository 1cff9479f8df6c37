"""The named protocols: short declarative entries (zone centres from REFERENCE.md section 5)."""

from __future__ import annotations

from vinebench.protocols.base import Protocol
from vinebench.protocols.zones import ZoneProtocol

TEMPO_ZONE_CENTRES = (
    (405156.7520412804, 5025041.790304738),
    (405104.76748520625, 5025096.011784253),
    (405154.7637688267, 5025158.401943873),
    (405179.49875482655, 5025142.53828079),
)
TEMPO_ZONE_HALF_WIDTH = 23.0
BLT_ZONE_CENTRES = (
    (663182.2045892889, 4479512.9661655035),
    (663141.6864696341, 4479464.87345549),
    (663116.3699680234, 4479498.778113787),
)
BLT_ZONE_HALF_WIDTH = 13.0

PROTOCOLS: tuple[Protocol, ...] = (
    ZoneProtocol(name="tempo_livox_zones", dataset="tempo-vine", sensor="livox",
                 description="TEMPO-VINE Livox MID360, test zones as queries, one database per run",
                 centres=TEMPO_ZONE_CENTRES, half_width=TEMPO_ZONE_HALF_WIDTH),
    ZoneProtocol(name="tempo_velo_zones", dataset="tempo-vine", sensor="velodyne",
                 description="TEMPO-VINE Velodyne VLP-16, test zones as queries, one database per run",
                 centres=TEMPO_ZONE_CENTRES, half_width=TEMPO_ZONE_HALF_WIDTH),
    ZoneProtocol(name="blt_zones", dataset="blt", sensor="ouster",
                 description="BLT Ktima Ouster OS1-16, test zones as queries, one database per run",
                 centres=BLT_ZONE_CENTRES, half_width=BLT_ZONE_HALF_WIDTH),
)

ENTRIES: dict[str, str] = {}
for _protocol in PROTOCOLS:
    globals()[_protocol.name] = _protocol
    ENTRIES[_protocol.name] = f"{__name__}:{_protocol.name}"
