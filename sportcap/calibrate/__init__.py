"""Sensor calibration from a log: level each sensor on its floor, register the sensors to the venue
and to each other, and check a given calibration (sportcap.calibrate.rig)."""

from sportcap.calibrate.marks import Mark, read_marks
from sportcap.calibrate.rig import (
    Calibration,
    Disagreement,
    calibrate,
    check,
    report_table,
    write_calibration,
)

__all__ = [
    "Calibration",
    "Disagreement",
    "Mark",
    "calibrate",
    "check",
    "read_marks",
    "report_table",
    "write_calibration",
]
