"""The servo-driver firmware (portable C, CiA 301 + CiA 402 CSP) and virtual drives.

Position unit on the bus: 1 count = 1 um of stroke, 0 = fully retracted.
"""

from firmware_proto.binding import COUNTS_PER_M, DriveCore, Nmt, OdEntry, SdoAbort, State402, od_table
from firmware_proto.frames import Frame
from firmware_proto.group import DriveGroup, parse_nodes
from firmware_proto.plant import ActuatorSpec, LeadScrewPlant, Plant
from firmware_proto.virtual_drive import ServoCalibration, VirtualDrive

__all__ = [
    "COUNTS_PER_M",
    "ActuatorSpec",
    "DriveCore",
    "DriveGroup",
    "Frame",
    "LeadScrewPlant",
    "Nmt",
    "OdEntry",
    "Plant",
    "SdoAbort",
    "ServoCalibration",
    "State402",
    "VirtualDrive",
    "od_table",
    "parse_nodes",
]
