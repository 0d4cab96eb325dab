"""The quadcopter: parameters, gains, rigid-body model, autopilots and battery (spec §11–12)."""

from sim.quadcopter.params import BatteryParams, QuadcopterParams

__all__ = ["BatteryParams", "QuadcopterParams"]
