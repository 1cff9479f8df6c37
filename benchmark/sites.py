"""The facts of the two datasets: their names, sensors and sites, each site's UTM zone, the test
zones of the zone-based protocols, the training tuple radii and the sampling steps.

Every module that needs one of these imports it from here (docs/reference.md sections 4 to 6).
"""

from __future__ import annotations

DATASETS: tuple[str, ...] = ("tempo-vine", "blt")
SENSORS: dict[str, tuple[str, ...]] = {"tempo-vine": ("velodyne", "livox"), "blt": ("ouster",)}
ALL_SENSORS: tuple[str, ...] = tuple(s for d in DATASETS for s in SENSORS[d])

SITES: dict[str, tuple[str, ...]] = {"tempo-vine": ("aglie",), "blt": ("ktima", "riseholme")}
# The UTM zone of each site; a site not listed gets the zone of its first fix.
SITE_ZONES: dict[str, int] = {"aglie": 32, "ktima": 34, "riseholme": 30}
# A BLT recording whose names give no site is placed by the zone of its first fix.
BLT_SITE_OF_ZONE: dict[int, str] = {SITE_ZONES[site]: site for site in SITES["blt"]}

# Test zones of the zone-based protocols: centres (easting, northing) in the site's UTM zone and
# the half-width of the axis-aligned squares around them, as in the code behind the paper.
TEMPO_ZONE_CENTRES: tuple[tuple[float, float], ...] = (
    (405156.7520412804, 5025041.790304738),
    (405104.76748520625, 5025096.011784253),
    (405154.7637688267, 5025158.401943873),
    (405179.49875482655, 5025142.53828079),
)
TEMPO_ZONE_HALF_WIDTH = 23.0
BLT_ZONE_CENTRES: tuple[tuple[float, float], ...] = (
    (663182.2045892889, 4479512.9661655035),
    (663141.6864696341, 4479464.87345549),
    (663116.3699680234, 4479498.778113787),
)
BLT_ZONE_HALF_WIDTH = 13.0

# Training tuples: positives closer than the first radius, non-negatives closer than the second (m).
TUPLE_RADII: dict[str, tuple[float, float]] = {"tempo-vine": (7.0, 15.0), "blt": (5.0, 12.0)}
# One scan kept every this many metres along a run's path when ingesting.
SAMPLING_STEP: dict[str, float] = {"tempo-vine": 1.0, "blt": 0.5}
