"""Test-session setup shared by every test module."""

from __future__ import annotations

import os

# skylamp speaks MAVLink 2 only (docs/mavlink-vehicle.md). pymavlink picks its dialect when
# mavutil is first imported, but mavwp asks the environment at call time: set it before any
# test module imports pymavlink, so test order cannot mix the two.
os.environ["MAVLINK20"] = "1"
