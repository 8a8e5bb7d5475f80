"""Model v3 of the robot: model v2's parts and fitted values, stepped so that its results do
not depend on the step, and a rigid replica that is a frame.

What differs from model v2 (model_v2.py), and why (docs/simulation.md has the measurements):
- The contact is underdamped (damping ratio 0.5 where v2's was critical): a nylon foot on a
  hard floor bounces (a coefficient of restitution of about 0.4-0.6 for nylon on steel or
  concrete), where a critically damped contact cannot bounce at all.
- The step is 0.25 ms, semi-implicit Euler: the contact's time constants (2-3 ms) span 9-12
  steps, and the distribution of a gait's speed over noise seeds is the same at half the step
  (`benchmarks/sim_fidelity.py`); v2's 0.5 ms was not. Every stiffness in the model is a
  spring a step resolves explicitly (tendons, the motors' back-EMF), so the implicit
  integrator's factorisation bought nothing.
- The feet collide with the floor only; the struts' capsules, which cover their ends, with the
  floor, and with each other where struts can meet: in the damaged robot (they do touch there;
  never in the intact robot or the replica).
- The rigid replica is the paper's: the six struts, each a body of its own, held by 24 stiff
  rods where the springs were (`rod_stiffness`), in the soft robot's loaded shape; v2's was
  a single rigid body that could not vibrate.
"""

from __future__ import annotations

from dataclasses import dataclass

from .model_v2 import SimParamsV2

MODEL = "v3"


@dataclass(frozen=True)
class SimParamsV3(SimParamsV2):
    """Model v2's parameters with v3's contact, step and rods (lengths in m, masses in kg)."""

    contact_dampratio: float = 0.5
    timestep: float = 0.00025
    #: axial stiffness (N/m) and damping (N s/m) of each of the rigid replica's 24 rods
    rod_stiffness: float = 20000.0
    rod_damping: float = 0.1

    model = MODEL
    integrator = "Euler"
    feet_touch_struts = False
    #: an intact robot's struts are held apart by the springs' pre-stress, the replica's by
    #: its rods: in 240 trials (20 gaits, 6 seeds each) neither's ever touched, so only the
    #: damaged robot's capsules are tested against each other (a quarter of a step's cost)
    struts_meet = ("damaged",)
    rigid_frame = True
