"""Limits of the real UR5 that both the driver's configuration and the controller stand-in check against.

The speed and acceleration bounds are the ranges ur-rtde checks every ``moveL`` / ``stopL`` argument against
(a value outside them raises there); the reach is the UR5's working radius from its base.
"""

from __future__ import annotations

#: Largest tool speed ur-rtde accepts for moveL (m/s).
TOOL_SPEED_MAX: float = 3.0
#: Largest tool acceleration (and stopL deceleration) ur-rtde accepts (m/s^2).
TOOL_ACCELERATION_MAX: float = 150.0
#: UR5 reach (m).
UR5_REACH_M: float = 0.85
#: Poses closer to the base than this (m) are refused as singular.
UR5_INNER_RADIUS_M: float = 0.12
