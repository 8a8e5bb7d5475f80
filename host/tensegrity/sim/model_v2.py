"""Model v2 of the robot: parameters measured, taken from datasheets or the paper where such a
number exists, fitted within physically plausible bounds only where none does.

What differs from model v1 (model.py), and why (docs/simulation.md has the sources):
- Motors are DC motors driving their eccentric mass: torque = k_t/R (V - k_e w), so the speed
  under load, the spin-up time and the stall follow from the motor's no-load speed and stall
  torque at the drive voltage and from the rotor's inertia; the command is the voltage
  (0.5 stopped, 0 and 1 full reverse and forward), as the Qik and the DRV88xx drivers give it.
  The eccentric moment is that of a 12-mm ERM (Precision Microdrives' 312-class).
- Springs are extension springs: no force below their free length (closed coils, or slack
  hooks), their initial tension T0 at it, and T0 + k (L - L_free) beyond, with k the paper's
  20.9 N/m. The initial tension pre-stresses the structure without shortening the springs, so
  the robot keeps its shape under its own weight and with one spring removed.
- The strut ends are the nylon screw heads and washers the paper's robot stands on: spheres
  with their own contact softness, and struts that touch the floor only there or along their
  body (a capsule), with friction fitted within the range for nylon on a hard floor.
- The floor contact is stiffer (a time constant of a few ms) with elliptic friction cones.
- The rigid replica keeps the soft robot's loaded shape (the paper's replica has the same
  dimensions as the robot standing, with rods where the springs were).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from . import VARIANTS
from .geometry import MOTOR_STRUTS, fmt, quat_z_to, resting_nodes, springs

MODEL = "v2"


@dataclass(frozen=True)
class SimParamsV2:
    """Physical parameters; lengths in m, masses in kg, unless the name says otherwise."""

    strut_length: float = 0.094  # paper
    strut_radius: float = 0.003175  # the 6.35-mm tube (paper)
    strut_mass: float = 0.0122  # 89 g (paper) less three motors, over six struts
    spring_stiffness: float = 20.9  # N/m: the paper's 0.209 N/cm
    spring_damping: float = 0.0156  # N s/m (fitted)
    #: free length of a spring (coils closed) as a fraction of the ideal node distance
    free_fraction: float = 1.003
    #: initial tension of an extension spring (N): the force at which it starts to extend
    initial_tension: float = 0.64
    #: the force ramp from 0 to the initial tension is spread over this length (m)
    tension_ramp: float = 0.0005
    motor_mass: float = 0.0045  # a 12-mm ERM's housing (312-class)
    #: eccentric moment (g mm): mass times radius of the eccentric weight
    eccentric_moment_g_mm: float = 1.17
    eccentric_radius_mm: float = 2.0
    #: no-load speed at full drive (Hz) and stall torque at full drive (N m)
    no_load_hz: float = 234.0
    stall_torque: float = 0.00225
    rotor_inertia: float = 4e-9  # kg m^2: a 12-mm ERM's rotor and shaft
    rotor_friction: float = 5e-8  # N m s: bearing drag beyond the no-load speed's
    motor_offset: float = 0.5
    #: the authors' kick-start: motors above 12/127 get full drive for kick_ms first
    kick_ms: float = 200.0
    kick_threshold: float = 12 / 127
    friction: float = 0.41  # nylon on the floor
    torsional_friction: float = 0.00074
    foot_radius: float = 0.004  # the nylon screw head and washer at each strut end
    contact_timeconst: float = 0.0029  # s
    contact_dampratio: float = 1.0
    foot_timeconst: float = 0.0022  # s: the nylon feet
    timestep: float = 0.0005
    damaged_spring: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "damaged_spring":
                if not (isinstance(v, int) and 0 <= v < 24):
                    raise ValueError(f"damaged_spring must be an integer in 0..23, got {v!r}")
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be finite and >= 0, got {v!r}")
        for name in (
            "strut_length",
            "strut_mass",
            "spring_stiffness",
            "no_load_hz",
            "stall_torque",
            "rotor_inertia",
            "timestep",
            "contact_timeconst",
            "foot_timeconst",
            "eccentric_moment_g_mm",
            "eccentric_radius_mm",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.free_fraction <= 1.2:
            raise ValueError(f"free_fraction must be in (0, 1.2], got {self.free_fraction!r}")
        if self.motor_offset >= 1:
            raise ValueError(f"motor_offset must be < 1, got {self.motor_offset!r}")
        if self.contact_timeconst < 2 * self.timestep or self.foot_timeconst < 2 * self.timestep:
            raise ValueError("contact time constants must be at least twice the timestep")

    model = MODEL
    #: how the model is stepped and built (model v3 changes these; docs/simulation.md)
    integrator = "implicitfast"
    #: whether the feet collide with the other struts (v2: every geom of a strut does)
    feet_touch_struts = True
    #: the variants whose struts' capsules are tested against each other when the feet touch
    #: the floor only (v3)
    struts_meet = VARIANTS
    #: the rigid replica as six struts held by rods (v3), or one body (v2)
    rigid_frame = False

    @property
    def eccentric_mass_kg(self) -> float:
        return self.eccentric_moment_g_mm / self.eccentric_radius_mm * 1e-3

    @property
    def peak_force_n(self) -> float:
        """m r w^2 at the no-load speed: an upper bound of the eccentric force."""
        w = 2 * math.pi * self.no_load_hz
        return self.eccentric_moment_g_mm * 1e-6 * w * w

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def with_(self, **changes: float) -> SimParamsV2:
        return replace(self, **changes)


def spring_free_lengths(p: SimParamsV2) -> np.ndarray:
    ends = resting_nodes(p.strut_length)
    return np.array(
        [
            p.free_fraction * float(np.linalg.norm(ends[i] - ends[j]))
            for i, j in springs(p.strut_length)
        ]
    )


def build_mjcf_v2(
    p: SimParamsV2, variant: str = "intact", rigid_poses: np.ndarray | None = None
) -> str:
    """The MJCF of a variant. The rigid replica needs the soft robot's loaded strut poses
    (6 x [x, y, z, qw, qx, qy, qz], from `loaded_poses`).

    Model v3's parameters (model_v3.SimParamsV3) build here too: its rigid replica is a frame
    of struts and rods (`rod_tendons`) where v2's is one body."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    L = p.strut_length
    ends = resting_nodes(L)
    lift = -ends[:, 2].min() + p.foot_radius + 0.001
    half = L / 2
    ecc_mass = p.eccentric_mass_kg
    ecc_r = p.eccentric_radius_mm * 1e-3
    w0 = 2 * math.pi * p.no_load_hz
    # a DC motor: torque = gain * V - damping * w, V = ctrl in [-1, 1] at full drive
    gain = p.stall_torque
    motor_damping = p.stall_torque / w0
    geom_solref = f"{p.contact_timeconst:.6g} {p.contact_dampratio:.6g}"
    foot_solref = f"{p.foot_timeconst:.6g} {p.contact_dampratio:.6g}"

    def strut_xml(k: int, pose: np.ndarray | None) -> str:
        if pose is None:
            a, b = ends[2 * k], ends[2 * k + 1]
            centre, quat = (a + b) / 2 + np.array([0, 0, lift]), quat_z_to(b - a)
        else:
            centre, quat = pose[:3], pose[3:]
        lines = [f'<body name="strut{k}" pos="{fmt(centre)}" quat="{fmt(quat)}">']
        if pose is None or p.rigid_frame:  # v2's replica: the struts inside one free body
            lines.append(f'<freejoint name="free{k}"/>')
        # v2: every geom of a strut touches the floor and the other struts. v3: the feet
        # touch the floor only; the capsules (which cover the strut ends) the floor, and each
        # other in the variants whose struts can meet (contype 1 meets the floor's
        # conaffinity 1, contype 2 a capsule's 2)
        if p.feet_touch_struts:
            caps_type, caps_affinity, foot_affinity = 1, 1, 1
        elif variant in p.struts_meet:
            caps_type, caps_affinity, foot_affinity = 3, 2, 0
        else:
            caps_type, caps_affinity, foot_affinity = 1, 0, 0
        lines.append(
            f'<geom name="strut{k}" type="capsule" size="{p.strut_radius:.6g} '
            f'{half - p.foot_radius:.6g}" mass="{p.strut_mass:.6g}" contype="{caps_type}" '
            f'conaffinity="{caps_affinity}" solref="{geom_solref}" rgba="0.15 0.15 0.15 1"/>'
        )
        for s, z in ((0, -half), (1, half)):
            lines.append(
                f'<geom name="foot{2 * k + s}" type="sphere" size="{p.foot_radius:.6g}" '
                f'pos="0 0 {z:.6g}" mass="0" contype="1" conaffinity="{foot_affinity}" '
                f'solref="{foot_solref}" rgba="0.9 0.9 0.8 1"/>'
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
                f'<joint name="rotor{m}" type="hinge" axis="1 0 0" '
                f'armature="{p.rotor_inertia:.6g}" damping="{p.rotor_friction:.6g}"/>'
                f'<geom type="sphere" size="0.0012" pos="0 {ecc_r:.6g} 0" '
                f'mass="{ecc_mass:.6g}" contype="0" conaffinity="0" rgba="0.8 0.3 0.1 1"/>'
                f"</body></body>"
            )
        if k == 0:
            lines.append('<site name="imu" pos="0 0.006 0" size="0.003"/>')
        lines.append("</body>")
        return "\n".join(lines)

    bodies = []
    tendons, actuators = [], []
    if variant == "rigid":
        if rigid_poses is None:
            raise ValueError(
                "the rigid replica is built in the soft robot's loaded shape: "
                "give rigid_poses (loaded_poses of the intact robot)"
            )
        if p.rigid_frame:
            bodies += [strut_xml(k, rigid_poses[k]) for k in range(6)]
            tendons += rod_tendons(p, rigid_poses)
        else:
            inner = "\n".join(strut_xml(k, rigid_poses[k]) for k in range(6))
            bodies.append(f'<body name="frame" pos="0 0 0"><freejoint name="free"/>{inner}</body>')
    else:
        bodies += [strut_xml(k, None) for k in range(6)]

    free = spring_free_lengths(p)
    if variant != "rigid":
        ramp_k = p.initial_tension / max(p.tension_ramp, 1e-6)
        for s, (i, j) in enumerate(springs(L)):
            if variant == "damaged" and s == p.damaged_spring:
                continue
            lf = float(free[s])
            tendons.append(
                f'<spatial name="spring{s}" stiffness="{p.spring_stiffness:.6g}" '
                f'damping="{p.spring_damping:.6g}" springlength="0 {lf:.6g}" width="0.0008" '
                f'rgba="0.2 0.5 0.9 1"><site site="end{i}"/><site site="end{j}"/></spatial>'
            )
            if p.initial_tension > 0:
                # the initial tension: 0 below the free length, ramping to T0 over
                # tension_ramp, then T0 (a pulling force: negative along the tendon)
                actuators.append(
                    f'<general name="tension{s}" tendon="spring{s}" gainprm="0" '
                    f'biastype="affine" biasprm="{ramp_k * lf:.6g} {-ramp_k:.6g} 0" '
                    f'forcelimited="true" forcerange="{-p.initial_tension:.6g} 0" '
                    f'ctrllimited="false"/>'
                )

    motors = "\n".join(
        f'<general name="motor{m}" joint="rotor{m}" gainprm="{gain:.6g}" biastype="affine" '
        f'biasprm="0 0 {-motor_damping:.6g}" ctrllimited="true" ctrlrange="-1 1"/>'
        for m in range(3)
    )

    return f"""<mujoco model="tensegrity-{variant}-v2">
<compiler angle="degree" autolimits="true"/>
<option timestep="{p.timestep:.6g}" integrator="{p.integrator}" cone="elliptic"/>
<default>
  <geom friction="{p.friction:.6g} {p.torsional_friction:.6g} 0.0001" condim="4"
        contype="1" conaffinity="0"/>
</default>
<visual><global offwidth="640" offheight="480"/></visual>
<worldbody>
  <light pos="0 0 1" dir="0 0 -1" directional="true"/>
  <geom name="floor" type="plane" size="5 5 0.1" contype="0" conaffinity="1"
        solref="{geom_solref}" rgba="0.9 0.9 0.85 1"/>
  {"".join(bodies)}
</worldbody>
<tendon>
{chr(10).join(tendons)}
</tendon>
<actuator>
{motors}
{chr(10).join(actuators)}
</actuator>
<sensor>
  <accelerometer name="accel" site="imu"/>
  <gyro name="gyro" site="imu"/>
</sensor>
</mujoco>
"""


def strut_end_positions(poses: np.ndarray, strut_length: float) -> np.ndarray:
    """The 12 strut ends (12, 3) of six strut poses (x, y, z, qw, qx, qy, qz); strut k's
    ends 2k and 2k + 1 lie at -L/2 and +L/2 along its z axis."""
    out = np.zeros((12, 3))
    for k, pose in enumerate(poses):
        w, x, y, z = pose[3:]
        axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        out[2 * k] = pose[:3] - axis * strut_length / 2
        out[2 * k + 1] = pose[:3] + axis * strut_length / 2
    return out


def rod_tendons(p, poses: np.ndarray) -> list[str]:
    """The rigid replica's 24 rods where the springs were: straight members between strut ends
    that push as well as pull (a spatial tendon's spring acts both ways about its one rest
    length), at their length in the given shape, so that the frame stands unstressed."""
    ends = strut_end_positions(poses, p.strut_length)
    out = []
    for r, (i, j) in enumerate(springs(p.strut_length)):
        length = float(np.linalg.norm(ends[i] - ends[j]))
        out.append(
            f'<spatial name="rod{r}" stiffness="{p.rod_stiffness:.6g}" '
            f'damping="{p.rod_damping:.6g}" springlength="{length:.6g}" width="0.0008" '
            f'rgba="0.1 0.1 0.1 1"><site site="end{i}"/><site site="end{j}"/></spatial>'
        )
    return out
