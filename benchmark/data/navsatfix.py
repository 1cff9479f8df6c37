"""sensor_msgs/NavSatFix: the GNSS fixes of a bag, with their status."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NAVSATFIX = "sensor_msgs/msg/NavSatFix"


@dataclass
class FixColumns:
    """Fixes of one topic as they were read (nothing dropped yet)."""

    header_ns: list[int]
    log_ns: list[int]
    status: list[int]
    lat: list[float]
    lon: list[float]
    alt: list[float]

    @classmethod
    def empty(cls) -> "FixColumns":
        return cls([], [], [], [], [], [])

    def append(self, msg, log_ns: int) -> None:
        stamp = msg.header.stamp
        self.header_ns.append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        self.log_ns.append(int(log_ns))
        self.status.append(int(msg.status.status))
        self.lat.append(float(msg.latitude))
        self.lon.append(float(msg.longitude))
        self.alt.append(float(msg.altitude))

    def __len__(self) -> int:
        return len(self.log_ns)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"header_ns": np.asarray(self.header_ns, dtype=np.int64),
                "log_ns": np.asarray(self.log_ns, dtype=np.int64),
                "status": np.asarray(self.status, dtype=np.int64),
                "lat": np.asarray(self.lat, dtype=np.float64),
                "lon": np.asarray(self.lon, dtype=np.float64),
                "alt": np.asarray(self.alt, dtype=np.float64)}
