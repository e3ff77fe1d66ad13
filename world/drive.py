"""Drive models: turn a robot's command into a limited, ramped velocity set point.

Holonomic (the XR4000): the command is (vx_mps, vy_mps, omega_radps) in the world frame; the
linear speed is capped as a vector. Unicycle (the Labmate, paper eq. 6): the command is
(v_mps, ignored, omega_radps) in the robot's frame; with a minimum turning radius r, |omega| is
capped at |v| / r, so a unicycle with a turning radius cannot turn on the spot.

A set point moves towards its target by at most accel_mps2_max * dt (linear) and
alpha_radps2_max * dt (angular) per step: the wheels' acceleration limit. The physics then
tracks the set point with the traction force (see `world.physics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scenarios.schema import Drive, RobotType

SetPoint = tuple[float, float, float]
STOP: SetPoint = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class DriveLimits:
    """Speed, acceleration and turning limits of one robot type."""

    unicycle: bool
    speed_mps_max: float
    accel_mps2_max: float
    omega_radps_max: float
    alpha_radps2_max: float
    turn_radius_m_min: float

    @classmethod
    def of(cls, rtype: RobotType) -> DriveLimits:
        """The limits of a scenario robot type."""
        return cls(
            unicycle=rtype.drive is Drive.UNICYCLE,
            speed_mps_max=rtype.speed_mps_max,
            accel_mps2_max=rtype.accel_mps2_max,
            omega_radps_max=rtype.omega_radps_max,
            alpha_radps2_max=rtype.alpha_radps2_max,
            turn_radius_m_min=rtype.turn_radius_m_min,
        )


def _clip(x: float, bound: float) -> float:
    return max(-bound, min(bound, x))


def _toward(x: float, target: float, step: float) -> float:
    return target if abs(target - x) <= step else x + math.copysign(step, target - x)


def _turn_limited(v: float, omega: float, lim: DriveLimits) -> float:
    if lim.turn_radius_m_min <= 0.0:
        return omega
    return _clip(omega, abs(v) / lim.turn_radius_m_min)


def limit_command(u: SetPoint, lim: DriveLimits) -> SetPoint:
    """The command clipped to the robot's speed and turning limits."""
    omega = _clip(u[2], lim.omega_radps_max)
    if lim.unicycle:
        v = _clip(u[0], lim.speed_mps_max)
        return (v, 0.0, _turn_limited(v, omega, lim))
    speed = math.hypot(u[0], u[1])
    if speed <= lim.speed_mps_max:
        return (u[0], u[1], omega)
    scale = lim.speed_mps_max / speed
    return (u[0] * scale, u[1] * scale, omega)


def ramp(current: SetPoint, target: SetPoint, lim: DriveLimits, dt_s: float) -> SetPoint:
    """One step of the set point towards the target under the acceleration limits."""
    return ramp_by(current, target, lim, lim.accel_mps2_max * dt_s, lim.alpha_radps2_max * dt_s)


def ramp_by(
    current: SetPoint, target: SetPoint, lim: DriveLimits, dv_max: float, domega_max: float
) -> SetPoint:
    """`ramp` with the step's limits given: dv_max = accel_mps2_max x dt, domega_max =
    alpha_radps2_max x dt (the world computes them once per robot). Where the set point
    reaches its target, the target's own floats are handed on (`Physics.set_setpoint` then
    knows them for the values it has set)."""
    w, w_target = current[2], target[2]
    gap = w_target - w
    omega = w_target if abs(gap) <= domega_max else w + math.copysign(domega_max, gap)
    if lim.unicycle:
        v = _toward(current[0], target[0], dv_max)
        return (v, 0.0, _turn_limited(v, omega, lim))
    dx, dy = target[0] - current[0], target[1] - current[1]
    dv = math.hypot(dx, dy)
    if dv <= dv_max:
        return (target[0], target[1], omega)
    return (current[0] + dx * dv_max / dv, current[1] + dy * dv_max / dv, omega)
