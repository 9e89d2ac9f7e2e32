"""What the two car plants share beyond the papers' car (:mod:`mjfault.design_models.vehicle`)."""

from __future__ import annotations

__all__ = ['PHYSICS_DT', 'MIN_SPEED', 'ROAD_TARGET']

PHYSICS_DT = 1e-3  # the MJCF timestep; the nominal plant's default step
MIN_SPEED = 1.0  # [m/s] floor of the longitudinal speed in the slip angles
ROAD_TARGET = "road"  # geom whose friction[0] is mu
