"""What the simulated webcam sees besides the robot's struts and springs: the printed cards on
the robot (vision/markers.py's layout, on the struts as a user glues them), the floor markers
with their white margins, the ChArUco board on a handle for calibration views, a dark matte
floor; all massless and contact-free, added to a copy of the robot's model (sim/camera.py
renders it), and the cards as a user measures them on the simulated robot.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np


def _card_mesh(name: str, half: float, thick: float = 0.0003) -> str:
    """A thin square plate whose top face carries a texture the right way up (as printed);
    its back and edges take the texture's corner pixel (the white margin: plain card)."""
    verts = []
    for z in (thick / 2, -thick / 2):
        verts += [(-half, half, z), (half, half, z), (half, -half, z), (-half, -half, z)]
    tex = [(0, 0), (1, 0), (1, 1), (0, 1)] + [(0.002, 0.002)] * 4
    faces = [(0, 3, 2), (0, 2, 1), (4, 5, 6), (4, 6, 7)]
    f = " ".join
    return (
        f'<mesh name="{name}" vertex="{f(f"{v:.6g}" for p in verts for v in p)}" '
        f'texcoord="{f(f"{v:g}" for p in tex for v in p)}" '
        f'face="{f(str(i) for t in faces for i in t)}"/>'
    )


def _png(img: np.ndarray) -> bytes:
    from ..vision import load_cv2

    cv2 = load_cv2()
    rgb = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    ok, buf = cv2.imencode(".png", rgb)
    return buf.tobytes()


@dataclass
class Scene:
    """What the camera sees besides the robot: the cards on it, markers on the floor, and,
    for calibration, the ChArUco board on a handle (a mocap body, out of sight until used)."""

    robot_markers: object = None
    floor_markers: object = None
    board: object = None
    #: a dark matte mat, as docs/hardware.md asks for (the white feet stand out on it)
    floor_rgb: tuple[float, float, float] = (0.13, 0.13, 0.14)
    extra_assets: dict = field(default_factory=dict)


def _quat_from_axes(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    import mujoco

    R = np.column_stack([x, y, z])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.ravel())
    return q


def decorate(xml: str, robot, height_m: float, fovy_deg: float, scene: Scene) -> tuple[str, dict]:
    """The robot's MJCF with the cards, the floor markers, the board and a camera height_m over
    the floor's origin, looking down, of vertical field fovy_deg, added."""
    from ..vision.markers import CharucoSpec, FloorMarkers, RobotMarkers, marker_image
    from .geometry import fmt

    rm = scene.robot_markers or RobotMarkers()
    fm = scene.floor_markers or FloorMarkers()
    board = scene.board or CharucoSpec()
    assets: dict[str, bytes] = {}
    asset_xml = []
    # the cards: card k on strut k, facing out of the robot as it stands settled
    card_margin = (rm.card_mm - rm.marker_mm) / 2 / (rm.marker_mm / 6)
    asset_xml.append(_card_mesh("card", rm.card_mm / 2000))
    ends = robot.markers()
    centre = ends.mean(0)
    cards = {}
    mj = robot._mj
    for j, mid in enumerate(rm.ids):
        k, offset = rm.strut_of(j)
        body = mj.mj_name2id(robot.model, mj.mjtObj.mjOBJ_BODY, f"strut{k}")
        R = robot.data.xmat[body].reshape(3, 3)
        c = robot.data.xpos[body]
        axis = R[:, 2]
        d = c - centre
        d -= np.dot(d, axis) * axis
        n_local = R.T @ (d / np.linalg.norm(d))
        along = np.array([0.0, 0.0, 1.0])
        across = np.cross(n_local, along)
        turn = math.radians(rm.turn_deg)
        x = math.cos(turn) * along + math.sin(turn) * across
        y = np.cross(n_local, x)
        q = _quat_from_axes(x, y, n_local)
        pos = (rm.lift_mm / 1000 - 0.00015) * n_local + offset * along
        assets[f"card{j}.png"] = _png(marker_image(mid, 20, card_margin))
        asset_xml.append(
            f'<texture name="card{j}" type="2d" file="card{j}.png"/>'
            f'<material name="card{j}" texture="card{j}" specular="0.1"/>'
        )
        cards[k] = cards.get(k, "") + (
            f'<geom name="card{j}" type="mesh" mesh="card" material="card{j}" '
            f'pos="{fmt(pos)}" quat="{fmt(q)}" contype="0" conaffinity="0" mass="0" group="1"/>'
        )
    for k, geom in cards.items():
        xml, n = re.subn(
            rf'(<body name="strut{k}"[^>]*>(?:\s*<freejoint[^>]*/>)?)',
            lambda m, g=geom: m.group(1) + g,
            xml,
            count=1,
        )
        if n != 1:
            raise RuntimeError(f"strut{k} not found in the model")
    # the floor markers, with a white margin as cut from the sheet
    pad = 5.0
    asset_xml.append(_card_mesh("fcard", (fm.marker_mm + 2 * pad) / 2000))
    floor_geoms = []
    for mid, (fx, fy) in fm.places.items():
        assets[f"floor{mid}.png"] = _png(marker_image(mid, 20, pad / (fm.marker_mm / 6)))
        asset_xml.append(
            f'<texture name="floor{mid}" type="2d" file="floor{mid}.png"/>'
            f'<material name="floor{mid}" texture="floor{mid}" specular="0"/>'
        )
        floor_geoms.append(
            f'<geom name="floor{mid}" type="mesh" mesh="fcard" '
            f'material="floor{mid}" pos="{fx / 100:.6g} {fy / 100:.6g} 0.00016" '
            'contype="0" conaffinity="0" mass="0"/>'
        )
    # the board on its handle, hidden under the floor until a calibration moves it
    bw, bh = board.squares_x * board.square_mm / 1000, board.squares_y * board.square_mm / 1000
    assets["board.png"] = _png(board.image(10.0))
    asset_xml.append(
        _card_mesh("boardmesh", 0.5).replace('vertex="', f'scale="{bw:g} {bh:g} 1" vertex="', 1)
    )
    asset_xml.append(
        '<texture name="board" type="2d" file="board.png"/>'
        '<material name="board" texture="board" specular="0"/>'
    )
    world = "\n".join(floor_geoms) + (
        '<body name="board" mocap="true" pos="0 0 -1"><geom type="mesh" mesh="boardmesh" '
        'material="board" contype="0" conaffinity="0" mass="0"/></body>'
        f'<camera name="webcam" pos="0 0 {height_m:.6g}" xyaxes="1 0 0 0 1 0" '
        f'fovy="{fovy_deg:.6g}"/>'
        '<light pos="0.4 -0.3 1.2" dir="-0.3 0.2 -1" directional="true" diffuse="0.35 0.35 0.35"'
        ' castshadow="false"/>'
    )
    xml = xml.replace(
        "<worldbody>", "<asset>" + "".join(asset_xml) + "</asset>\n<worldbody>\n" + world, 1
    )
    r, g, b = scene.floor_rgb
    xml = re.sub(
        r'(<geom name="floor"[^>]*?)rgba="[^"]*"', rf'\1rgba="{r} {g} {b} 1"', xml, count=1
    )
    xml = xml.replace(
        "<visual>",
        '<visual><headlight ambient="0.45 0.45 0.45" diffuse="0.35 0.35 0.35" specular="0 0 0"/>',
        1,
    )
    return xml, assets


def measured_markers(robot, **kw):
    """The robot's cards as a user measures them on the simulated robot at rest: the gap
    between parallel struts from the settled shape, the rest of the printed defaults."""
    from ..vision.markers import RobotMarkers

    ends = robot.markers()
    mids = (ends[0::2] + ends[1::2]) / 2
    gap = np.mean([np.linalg.norm(mids[2 * k] - mids[2 * k + 1]) for k in range(3)])
    return RobotMarkers(pair_gap_mm=round(float(gap) * 1000, 1), **kw)
