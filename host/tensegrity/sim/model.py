"""The robot described from parameters, written out as MJCF (MuJoCo's XML).

Geometry: Skelton's TR-6 (expanded octahedron): six struts of length L in three parallel pairs,
one pair along each axis; strut ends at the cyclic permutations of (0, +-L/4, +-L/2). Each end
has four springs to the nearest ends of other struts: 24 springs, tension only (a spring pulls
when longer than its rest length and is slack when shorter). Three struts carry a vibration
motor: an eccentric mass on a hinge perpendicular to the strut, driven by a velocity servo.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from . import VARIANTS
from .geometry import MOTOR_STRUTS, fmt, nodes, quat_z_to, resting_nodes, springs

__all__ = ["VARIANTS", "SimParams", "build_mjcf", "nodes", "springs", "resting_nodes"]


@dataclass(frozen=True)
class SimParams:
    """Physical parameters; lengths in m, masses in kg, unless the name says otherwise.

    The defaults of the eccentric mass, full speed, friction, contact softness and spring rest
    length are the calibration's (docs/simulation.md); the rest are the paper's or measured.
    """

    strut_length: float = 0.094
    strut_radius: float = 0.003175
    strut_mass: float = 0.0115
    spring_stiffness: float = 20.9  # N/m (0.209 N/cm, the paper's springs)
    spring_damping: float = 0.05  # N s/m
    #: rest length as a fraction of the node distance of the ideal shape (below 1: pre-stress)
    rest_fraction: float = 0.4161
    motor_mass: float = 0.0060  # the motor's housing, on its strut
    eccentric_mass_g: float = 1.253
    eccentric_radius_mm: float = 12.0
    full_speed_hz: float = 130.0
    #: where the motor sits along its strut, from its centre, as a fraction of the half length
    motor_offset: float = 0.5
    friction: float = 0.8777
    torsional_friction: float = 0.00498
    #: contact softness: MuJoCo solref time constant (s) and damping ratio
    contact_timeconst: float = 0.01495
    contact_dampratio: float = 1.0
    timestep: float = 0.0005
    #: which spring the damaged variant lacks (0-23)
    damaged_spring: int = 0

    model = "v1"  # not a field: which builder the robot uses

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "damaged_spring":
                if not (isinstance(v, int) and 0 <= v < 24):
                    raise ValueError(f"damaged_spring must be an integer in 0..23, got {v!r}")
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{f.name} must be finite and > 0, got {v!r}")
        if self.rest_fraction > 1.5:
            raise ValueError(f"rest_fraction must be <= 1.5, got {self.rest_fraction!r}")
        if self.motor_offset >= 1:
            raise ValueError(f"motor_offset must be < 1, got {self.motor_offset!r}")

    @property
    def eccentric_moment_g_mm(self) -> float:
        return self.eccentric_mass_g * self.eccentric_radius_mm

    @property
    def peak_force_n(self) -> float:
        """m r w^2 at full speed."""
        w = 2 * math.pi * self.full_speed_hz
        return self.eccentric_mass_g * 1e-3 * self.eccentric_radius_mm * 1e-3 * w * w

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def with_(self, **changes: float) -> SimParams:
        return replace(self, **changes)


def build_mjcf(params: SimParams, variant: str = "intact") -> str:
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    p = params
    L = p.strut_length
    ends = resting_nodes(L)
    # stand on a face: lift so the lowest end is one strut radius above the floor
    lift = -ends[:, 2].min() + p.strut_radius + 0.002
    half = L / 2
    ecc_mass = p.eccentric_mass_g * 1e-3
    ecc_r = p.eccentric_radius_mm * 1e-3
    omega = 2 * math.pi * p.full_speed_hz
    rotor_inertia = 2e-8  # kg m^2: armature of the rotor hinge (an ERM rotor and shaft)
    solref = f"{p.contact_timeconst:.6g} {p.contact_dampratio:.6g}"

    def strut_xml(k: int, free: bool) -> str:
        a, b = ends[2 * k], ends[2 * k + 1]
        centre = (a + b) / 2 + np.array([0, 0, lift])
        quat = quat_z_to(b - a)
        lines = [f'<body name="strut{k}" pos="{fmt(centre)}" quat="{fmt(quat)}">']
        if free:
            lines.append(f'<freejoint name="free{k}"/>')
        # struts collide with the floor and with each other (not through each other)
        lines.append(
            f'<geom name="strut{k}" type="capsule" size="{p.strut_radius:.6g} {half:.6g}" '
            f'mass="{p.strut_mass:.6g}" contype="1" conaffinity="1" rgba="0.15 0.15 0.15 1"/>'
        )
        lines.append(f'<site name="end{2 * k}" pos="0 0 {-half:.6g}" size="0.002"/>')
        lines.append(f'<site name="end{2 * k + 1}" pos="0 0 {half:.6g}" size="0.002"/>')
        if k in MOTOR_STRUTS:
            m = MOTOR_STRUTS.index(k)
            z = p.motor_offset * half
            lines.append(
                f'<body name="motor{m}" pos="0 {p.strut_radius + 0.004:.6g} {z:.6g}">'
                f'<geom type="cylinder" size="0.006 0.0017" mass="{p.motor_mass:.6g}" '
                f'euler="0 90 0" contype="0" conaffinity="0" rgba="0.7 0.7 0.7 1"/>'
                f'<body name="rotor{m}">'
                f'<joint name="rotor{m}" type="hinge" axis="1 0 0" armature="{rotor_inertia:.3g}" '
                f'damping="0"/>'
                f'<geom type="sphere" size="0.0015" pos="0 {ecc_r:.6g} 0" mass="{ecc_mass:.6g}" '
                f'contype="0" conaffinity="0" rgba="0.8 0.3 0.1 1"/>'
                f"</body></body>"
            )
        if k == 0:
            lines.append('<site name="imu" pos="0 0.006 0" size="0.003"/>')
        lines.append("</body>")
        return "\n".join(lines)

    bodies = []
    if variant == "rigid":
        # the rigid replica: struts held in place by rigid rods: one body
        inner = "\n".join(strut_xml(k, free=False) for k in range(6))
        bodies.append(f'<body name="frame" pos="0 0 0"><freejoint name="free"/>{inner}</body>')
    else:
        bodies += [strut_xml(k, free=True) for k in range(6)]

    tendons = []
    if variant != "rigid":
        for s, (i, j) in enumerate(springs(L)):
            if variant == "damaged" and s == p.damaged_spring:
                continue
            rest = p.rest_fraction * float(np.linalg.norm(ends[i] - ends[j]))
            tendons.append(
                f'<spatial name="spring{s}" stiffness="{p.spring_stiffness:.6g}" '
                f'damping="{p.spring_damping:.6g}" springlength="0 {rest:.6g}" width="0.0008" '
                f'rgba="0.2 0.5 0.9 1"><site site="end{i}"/><site site="end{j}"/></spatial>'
            )

    actuators = "\n".join(
        f'<velocity name="motor{m}" joint="rotor{m}" kv="{rotor_inertia / 0.03:.6g}" '
        f'ctrlrange="{-omega:.6g} {omega:.6g}" ctrllimited="true"/>'
        for m in range(3)
    )

    return f"""<mujoco model="tensegrity-{variant}">
<compiler angle="degree" autolimits="true"/>
<option timestep="{p.timestep:.6g}" integrator="implicitfast" cone="pyramidal"/>
<default>
  <geom friction="{p.friction:.6g} {p.torsional_friction:.6g} 0.0001" condim="4"
        solref="{solref}" contype="1" conaffinity="0"/>
</default>
<visual><global offwidth="640" offheight="480"/></visual>
<worldbody>
  <light pos="0 0 1" dir="0 0 -1" directional="true"/>
  <geom name="floor" type="plane" size="5 5 0.1" contype="0" conaffinity="1"
        rgba="0.9 0.9 0.85 1"/>
  {"".join(bodies)}
</worldbody>
<tendon>
{chr(10).join(tendons)}
</tendon>
<actuator>
{actuators}
</actuator>
<sensor>
  <accelerometer name="accel" site="imu"/>
  <gyro name="gyro" site="imu"/>
</sensor>
</mujoco>
"""
