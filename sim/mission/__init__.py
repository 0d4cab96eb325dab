"""Single-drone missions (spec §14, §19): configuration, the run loop and its record."""

from sim.mission.config import (
    MissionConfig,
    is_mission_preset,
    load_mission,
    validate_mission,
)
from sim.mission.record import MissionRecord
from sim.mission.run import run_mission

__all__ = [
    "MissionConfig",
    "MissionRecord",
    "is_mission_preset",
    "load_mission",
    "run_mission",
    "validate_mission",
]
