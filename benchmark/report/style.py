"""How every figure of the report draws a method, a dataset and a protocol: one fixed colour and
marker per method (Random dashed grey), one colour per dataset, and readable names.

A method the table below does not know takes its base method's marker with a colour of its own
(a design choice or output size of the paper's studies: a colour of its study's), or else a
colour and marker chosen from its name, so that it keeps them from one report to the next.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from vinebench.hashing import config_hash
from vinebench.registry import parse_method_spec


@dataclass(frozen=True)
class MethodStyle:
    colour: str
    marker: str
    linestyle: str = "-"

    def line(self) -> dict:
        """Keyword arguments of Axes.plot for a line of this method."""
        return {"color": self.colour, "marker": self.marker, "linestyle": self.linestyle}


RANDOM = MethodStyle("#7f7f7f", "x", "--")
METHODS: dict[str, MethodStyle] = {
    "pointnetvlad": MethodStyle("#1f77b4", "o"),
    "lpdnet": MethodStyle("#ff7f0e", "s"),
    "scan_context": MethodStyle("#2ca02c", "^"),
    "fpfh": MethodStyle("#8c564b", "v"),
    "minkloc3dv2": MethodStyle("#9467bd", "D"),
    "minkunext": MethodStyle("#d62728", "P"),
    "minkunext_vine": MethodStyle("#e377c2", "*"),
    "random": RANDOM,
}
_SPARE_COLOURS = ("#17becf", "#bcbd22", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173")
_SPARE_MARKERS = ("h", "<", ">", "p", "d", "8", "X")

DATASETS: dict[str, str] = {"blt": "BLT", "tempo_velo": "TEMPO-VINE Velodyne",
                            "tempo_livox": "TEMPO-VINE Livox"}
DATASET_COLOURS: dict[str, str] = {"BLT": "#1b9e77", "TEMPO-VINE Velodyne": "#d95f02",
                                   "TEMPO-VINE Livox": "#7570b3"}
PROTOCOL_KINDS: dict[str, str] = {"zones": "zones", "months": "months",
                                  "packages": "Early / Mid / Late packages",
                                  "run2": "run 2 held out", "run2_months": "run 2 held out, by month",
                                  "oioo": "one in, one out"}


# The paper's studies draw their variants together, so each gets a colour of its own: design
# choices 1-9 nine distinct hues (grey left to Random), output sizes a sequence from large to small.
DESIGN_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                  "#bcbd22", "#17becf")
DIM_COLOURS = {256: "#0d0887", 192: "#5302a3", 128: "#8b0aa5", 64: "#b83289", 32: "#db5c68",
               16: "#f48849"}


def _study_colour(variant: str) -> str | None:
    found = re.fullmatch(r"(design|dim)(\d+)", variant)
    if found is None:
        return None
    number = int(found.group(2))
    if found.group(1) == "design":
        return DESIGN_COLOURS[number - 1] if 1 <= number <= len(DESIGN_COLOURS) else None
    return DIM_COLOURS.get(number)


def method_style(spec: str) -> MethodStyle:
    base, variant = parse_method_spec(spec)
    variant = variant or ""
    if spec in METHODS:
        return METHODS[spec]
    if base in METHODS and base == spec:
        return METHODS[base]
    number = int(config_hash(spec, 8), 16)
    if base in METHODS and _study_colour(variant):  # a variant of the paper's studies
        return MethodStyle(_study_colour(variant), METHODS[base].marker, METHODS[base].linestyle)
    if base in METHODS:  # a variant: its base's marker, another colour
        return MethodStyle(_SPARE_COLOURS[number % len(_SPARE_COLOURS)], METHODS[base].marker,
                           METHODS[base].linestyle)
    return MethodStyle(_SPARE_COLOURS[number % len(_SPARE_COLOURS)],
                       _SPARE_MARKERS[(number // 7) % len(_SPARE_MARKERS)])


def dataset_title(protocol: str) -> str:
    """'tempo_livox_zones' -> 'TEMPO-VINE Livox'."""
    for prefix in sorted(DATASETS, key=len, reverse=True):
        if protocol.startswith(prefix + "_"):
            return DATASETS[prefix]
    return protocol


def protocol_title(protocol: str) -> str:
    """'tempo_livox_zones' -> 'TEMPO-VINE Livox, zones'; an unknown name is returned as it is."""
    for prefix in sorted(DATASETS, key=len, reverse=True):
        rest = protocol.removeprefix(prefix + "_")
        if rest != protocol and rest in PROTOCOL_KINDS:
            return f"{DATASETS[prefix]}, {PROTOCOL_KINDS[rest]}"
    return protocol


def dataset_colour(dataset: str) -> str:
    return DATASET_COLOURS.get(dataset, _SPARE_COLOURS[int(config_hash(dataset, 8), 16)
                                                      % len(_SPARE_COLOURS)])


def device_label(device: str) -> str:
    """'cpu (1 threads)' -> 'CPU, 1 thread'; 'cuda (NVIDIA H100)' -> 'CUDA, NVIDIA H100'."""
    name, _, detail = device.partition(" (")
    detail = re.sub(r"\b1 threads\b", "1 thread", detail.removesuffix(")"))
    return f"{name.upper()}, {detail}" if detail else name.upper()
