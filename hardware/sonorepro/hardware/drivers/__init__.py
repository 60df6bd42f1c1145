"""Real device drivers behind the ``sonorepro.hardware.interfaces`` Protocols.

Each driver imports its vendor SDK (ur-rtde, pyserial, natnet, pyclariuscast) only when it connects, so importing
this package never needs the hardware. Build them from configuration with ``sonorepro.hardware.devices``.
"""

from sonorepro.hardware.drivers.clarius import ClariusUltrasound, load_pyclariuscast
from sonorepro.hardware.drivers.hex12 import Hex12Parser, Hex12Plausibility, Hex12Sensor
from sonorepro.hardware.drivers.natnet_tracker import NatNetTracker
from sonorepro.hardware.drivers.ur_rtde import UR5eRobot

__all__ = [
    "ClariusUltrasound",
    "Hex12Parser",
    "Hex12Plausibility",
    "Hex12Sensor",
    "NatNetTracker",
    "UR5eRobot",
    "load_pyclariuscast",
]
