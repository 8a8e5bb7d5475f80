"""The markers: twelve cards on the robot, a few on the floor, a ChArUco board for the camera.

The robot (docs/hardware.md, "A webcam as the tracker"). A TR-6 tensegrity has no flat top, rolls
from face to face, and each of its struts turns freely about its own axis (the springs hook on
the axis at the ends; in the simulator the motor struts roll by 90-180 degrees in a 3-s gait).
Everything on it is seen through the net of its 24 springs. So:
- each strut carries two cards, 20 mm either side of its middle, each on a 15-mm post standing
  out from the strut, so that the card sits at the level of the spring net, between springs,
  rather than under them (a card glued on the tube is crossed by a spring from any view above);
- the print is turned 45 degrees on the card (its diagonals along and across the strut), which
  keeps it clear of the neighbouring struts;
- a card fixes its strut's place and axis in the robot's frame but not its roll: the fit
  (struts.py) has a roll per seen strut; two struts seen fix the robot, and afterwards its
  white feet (the screw heads at the strut ends, which do not move when a strut rolls) keep it
  fixed when the cards turn away.
Each card's corners are known in the robot's frame from the TR-6's geometry (sim/geometry.py)
with the measured gap between parallel struts.

The floor. Markers lying flat at measured places give the floor's plane and axes; the robot's
position is its centre projected onto that plane, so its height above the floor does not
bias the distance (a floor homography would put the 4-cm-high centre 4% off at 1 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..sim.geometry import nodes
from . import VisionError, dictionary, load_cv2

A4_MM = (210.0, 297.0)


def _square(centre: np.ndarray, u: np.ndarray, v: np.ndarray, side: float) -> np.ndarray:
    """A marker's four corners in OpenCV's order (top-left, top-right, bottom-right,
    bottom-left as printed), u pointing right and v up on the print."""
    h = side / 2
    return np.array(
        [centre + h * (-u + v), centre + h * (u + v), centre + h * (u - v), centre + h * (-u - v)]
    )


@dataclass(frozen=True)
class RobotMarkers:
    """The cards on the robot: cards 2k and 2k+1 (marker ids[2k], ids[2k+1]) on strut k, on the
    side of end 2k and of end 2k+1 (sim/geometry.py), printed side out, the print's arrow along
    the strut towards end 2k+1 (and the print turned by turn_deg on the card)."""

    ids: tuple[int, ...] = tuple(range(12))
    #: cards on each strut: two, spread_mm either side of its middle (or one at the middle)
    per_strut: int = 2
    spread_mm: float = 20.0
    marker_mm: float = 20.0  # the black square, border included
    card_mm: float = 22.0  # the card it is printed on: a 1-mm white margin around it
    strut_length_mm: float = 94.0  # the paper's struts
    #: the distance between the axes of two parallel struts, measured on the robot (the ideal
    #: TR-6 has half the strut length; the springs' pre-tension pulls a real one tighter)
    pair_gap_mm: float = 47.0
    #: the card's face above the strut's axis: half the 6.35-mm tube, a 15-mm post and the
    #: card. On the tube itself a card lies under the spring net: from above, seen through a
    #: spring triangle, every card is crossed by a spring; on a post it sits at the net's
    #: level, between the springs, and is seen whole.
    lift_mm: float = 18.5
    foot_mm: float = 4.0  # the nylon screw head and washer each end stands on
    #: the print turned on the strut by this much: at 45 degrees its diagonals lie along and
    #: across the strut, so it fits between the neighbouring struts as they are seen from any
    #: resting face
    turn_deg: float = 45.0

    def __post_init__(self) -> None:
        n = 6 * self.per_strut
        if self.per_strut not in (1, 2) or len(self.ids) != n or len(set(self.ids)) != n:
            raise VisionError(
                f"the robot carries one or two cards per strut, {n} markers with distinct ids "
                f"here, got {self.ids}"
            )
        if not 0.2 * self.strut_length_mm < self.pair_gap_mm < self.strut_length_mm:
            raise VisionError(
                f"pair_gap_mm {self.pair_gap_mm:g} is no gap between parallel struts of "
                f"{self.strut_length_mm:g} mm (about half their length)"
            )
        if not 0 < self.marker_mm <= self.card_mm <= self.strut_length_mm / 2:
            raise VisionError(
                f"marker_mm {self.marker_mm:g} must be > 0 and fit its card ({self.card_mm:g} mm), "
                f"which must fit half a strut ({self.strut_length_mm / 2:g} mm)"
            )

    def ends(self) -> np.ndarray:
        """The 12 strut ends in the robot's frame (m), centred on the robot's centre: the TR-6
        of sim/geometry.py with the measured gap between parallel struts."""
        p = nodes(self.strut_length_mm / 1000)
        gap = p[0] - p[2]  # struts 0 and 1 are a pair: they differ only across
        scale = self.pair_gap_mm / 1000 / np.linalg.norm(gap)
        for k in range(6):
            mid = (p[2 * k] + p[2 * k + 1]) / 2
            p[2 * k : 2 * k + 2] += mid * (scale - 1)
        return p

    def rest_height_m(self) -> float:
        """The centre's height over the floor when the robot rests on a spring triangle (its
        usual pose): the distance from the centre to that triangle's plane, plus the feet."""
        p = self.ends()
        tri = p[[1, 5, 9]]  # ends (0, a, b), (b, 0, a), (a, b, 0): one of the eight triangles
        normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        normal /= np.linalg.norm(normal)
        return abs(float(normal @ tri[0])) + self.foot_mm / 1000

    def face_normals(self) -> np.ndarray:
        """The outward normals of the 20 triangles of the ends' hull (the faces it can rest
        on: 8 spring triangles, 12 with an edge between parallel struts), (20, 3)."""
        from scipy.spatial import ConvexHull

        hull = ConvexHull(self.ends())
        n = hull.equations[:, :3]
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def strut_of(self, j: int) -> tuple[int, float]:
        """Card j's strut and its place along it from the middle (m)."""
        if self.per_strut == 1:
            return j, 0.0
        return j // 2, (-1 if j % 2 == 0 else 1) * self.spread_mm / 1000

    def frames(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """(centre, u, v, n) of each card in the robot's frame: n out of the card."""
        p = self.ends()
        out = []
        for j in range(len(self.ids)):
            k, offset = self.strut_of(j)
            a, b = p[2 * k], p[2 * k + 1]
            mid = (a + b) / 2
            n = mid / np.linalg.norm(mid)
            along = (b - a) / np.linalg.norm(b - a)
            across = np.cross(n, along)
            c, s = math.cos(math.radians(self.turn_deg)), math.sin(math.radians(self.turn_deg))
            u, v = c * along + s * across, -s * along + c * across
            out.append((mid + offset * along + self.lift_mm / 1000 * n, u, v, n))
        return out

    def corners(self) -> dict[int, np.ndarray]:
        """marker id -> its four corners (4, 3) in the robot's frame, m."""
        return {
            i: _square(c, u, v, self.marker_mm / 1000)
            for i, (c, u, v, n) in zip(self.ids, self.frames(), strict=False)
        }


@dataclass(frozen=True)
class FloorMarkers:
    """Markers lying on the floor, printed side up, the print's right along the floor's +x:
    id -> (x, y) of its centre in cm, measured on the floor."""

    places: dict[int, tuple[float, float]] = field(
        default_factory=lambda: {
            20: (-20.0, 15.0),
            21: (20.0, 15.0),
            22: (20.0, -15.0),
            23: (-20.0, -15.0),
        }
    )
    marker_mm: float = 60.0

    def __post_init__(self) -> None:
        if not self.places:
            raise VisionError("at least one floor marker is needed to know where the floor is")
        if self.marker_mm <= 0:
            raise VisionError(f"floor marker_mm must be > 0, got {self.marker_mm:g}")

    def corners(self) -> dict[int, np.ndarray]:
        u, v = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
        return {
            i: _square(np.array([x / 100, y / 100, 0.0]), u, v, self.marker_mm / 1000)
            for i, (x, y) in self.places.items()
        }


@dataclass(frozen=True)
class CharucoSpec:
    """The calibration board: a chessboard with markers in its white squares (OpenCV's
    ChArUco), so that every corner is identified in a partial or tilted view. On A4."""

    squares_x: int = 7
    squares_y: int = 5
    square_mm: float = 30.0
    marker_mm: float = 22.0
    first_id: int = 30

    def n_markers(self) -> int:
        return self.squares_x * self.squares_y // 2

    def board(self):
        cv2 = load_cv2()
        ids = np.arange(self.first_id, self.first_id + self.n_markers(), dtype=np.int32)
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y),
            self.square_mm / 1000,
            self.marker_mm / 1000,
            dictionary(),
            ids,
        )

    def image(self, px_per_mm: float) -> np.ndarray:
        """The board as printed, 8-bit grey, at px_per_mm."""
        w = round(self.squares_x * self.square_mm * px_per_mm)
        h = round(self.squares_y * self.square_mm * px_per_mm)
        return self.board().generateImage((w, h), marginSize=0, borderBits=1)


def marker_image(marker_id: int, modules_px: int = 20, margin_modules: float = 0.0) -> np.ndarray:
    """One marker, 8-bit grey: 6 x modules_px square (4x4 and its border), with a white margin."""
    cv2 = load_cv2()
    img = cv2.aruco.generateImageMarker(dictionary(), int(marker_id), 6 * modules_px, borderBits=1)
    m = round(margin_modules * modules_px)
    if m:
        img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    return img


def check_ids(robot: RobotMarkers, floor: FloorMarkers, board: CharucoSpec | None = None) -> None:
    """VisionError if two markers of the setup share an id (the detector could not tell them)."""
    used: dict[int, str] = {}
    groups = [("robot", robot.ids), ("floor", tuple(floor.places))]
    if board is not None:
        groups.append(("board", tuple(range(board.first_id, board.first_id + board.n_markers()))))
    size = dictionary().bytesList.shape[0]
    for what, ids in groups:
        for i in ids:
            if not 0 <= i < size:
                raise VisionError(f"{what} marker id {i} is outside the dictionary's 0..{size - 1}")
            if i in used:
                raise VisionError(f"marker id {i} is used by the {used[i]} and the {what}")
            used[i] = what


# the printable sheet
def _draw_sheet(robot: RobotMarkers, floor: FloorMarkers, board: CharucoSpec):
    """matplotlib figures, one per A4 page, everything drawn in mm at its printed size."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    def page(landscape: bool = False):
        w, h = (A4_MM[1], A4_MM[0]) if landscape else A4_MM
        fig = Figure(figsize=(w / 25.4, h / 25.4))
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        ax.set_aspect("equal")
        ax.axis("off")
        return fig, ax, w, h

    def put(ax, img: np.ndarray, x: float, y: float, side_w: float, side_h: float) -> None:
        ax.imshow(
            img,
            cmap="gray",
            vmin=0,
            vmax=255,
            interpolation="nearest",
            extent=(x, x + side_w, y, y + side_h),
        )

    def ruler(ax, x: float, y: float) -> None:
        ax.plot([x, x + 100], [y, y], color="k", lw=0.8)
        for k in range(11):
            tick = 3 if k % 5 == 0 else 1.5
            ax.plot([x + 10 * k, x + 10 * k], [y, y + tick], color="k", lw=0.5)
        ax.text(
            x,
            y - 5,
            "this line must measure 100 mm: print at 100% (no 'fit to page')",
            fontsize=7,
            va="top",
        )

    figs = []
    fig, ax, w, h = page()
    ax.text(
        15,
        h - 12,
        "Robot cards: glue card k flat at the middle of strut k, print side out, "
        "its arrow along the strut",
        fontsize=7.5,
    )
    ax.text(
        15,
        h - 17,
        f"markers {robot.marker_mm:g} mm on {robot.card_mm:g}-mm cards "
        "(cut on the grey line); ArUco 4x4 dictionary",
        fontsize=7,
    )
    card = robot.card_mm
    margin = (card - robot.marker_mm) / 2
    for k, mid in enumerate(robot.ids):
        col, row = k % 3, k // 3
        x, y = 20 + col * (card + 25), h - 40 - card - row * (card + 20)
        ax.add_patch(
            matplotlib.patches.Rectangle((x, y), card, card, fill=False, edgecolor="0.6", lw=0.3)
        )
        put(ax, marker_image(mid), x + margin, y + margin, robot.marker_mm, robot.marker_mm)
        ax.annotate(
            "", xy=(x + card, y - 3), xytext=(x, y - 3), arrowprops={"arrowstyle": "->", "lw": 0.6}
        )
        ax.text(x, y - 6, f"strut {k} (end {2 * k} to {2 * k + 1}), id {mid}", fontsize=6, va="top")
    ruler(ax, 20, 15)
    figs.append(fig)

    fig, ax, w, h = page()
    ax.text(
        15,
        h - 12,
        f"Floor markers, {floor.marker_mm:g} mm: lay flat, print side up, "
        "the arrow along the floor's +x,",
        fontsize=7.5,
    )
    ax.text(
        15,
        h - 17,
        "their centres where the tracker config says (cut on the grey line, "
        "keeping the white margin)",
        fontsize=7.5,
    )
    s, pad = floor.marker_mm, 5.0
    for k, (mid, (fx, fy)) in enumerate(sorted(floor.places.items())):
        col, row = k % 2, k // 2
        x, y = 25 + col * (s + 2 * pad + 25), h - 35 - s - row * (s + 2 * pad + 18)
        if y < 40:
            break  # more floor markers than one page holds: print them one by one
        ax.add_patch(
            matplotlib.patches.Rectangle(
                (x - pad, y - pad), s + 2 * pad, s + 2 * pad, fill=False, edgecolor="0.6", lw=0.3
            )
        )
        put(ax, marker_image(mid), x, y, s, s)
        ax.annotate(
            "",
            xy=(x + s, y - pad - 3),
            xytext=(x, y - pad - 3),
            arrowprops={"arrowstyle": "->", "lw": 0.6},
        )
        ax.text(x, y - pad - 6, f"id {mid} at ({fx:g}, {fy:g}) cm", fontsize=6, va="top")
    ruler(ax, 20, 15)
    figs.append(fig)

    fig, ax, w, h = page(landscape=True)
    bw, bh = board.squares_x * board.square_mm, board.squares_y * board.square_mm
    x0, y0 = (w - bw) / 2, (h - bh) / 2 + 8
    put(ax, board.image(10.0), x0, y0, bw, bh)
    ax.text(
        x0,
        y0 + bh + 4,
        f"Calibration board: ChArUco {board.squares_x}x{board.squares_y}, "
        f"squares {board.square_mm:g} mm, markers {board.marker_mm:g} mm (ids from "
        f"{board.first_id}). Glue it flat on card or board.",
        fontsize=7,
    )
    ruler(ax, x0, y0 - 10)
    figs.append(fig)
    return figs


def write_sheet(
    out: str | Path,
    robot: RobotMarkers | None = None,
    floor: FloorMarkers | None = None,
    board: CharucoSpec | None = None,
) -> list[Path]:
    """The markers and the board at their printed size: a PDF of three A4 pages, or for a
    .png name one PNG a page at 300 dpi (OUT-1.png, OUT-2.png, OUT-3.png). The files written."""
    robot, floor, board = robot or RobotMarkers(), floor or FloorMarkers(), board or CharucoSpec()
    check_ids(robot, floor, board)
    path = Path(out)
    if path.suffix.lower() not in (".pdf", ".png"):
        raise VisionError(f"--out must name a .pdf (or .png) file, got {str(path)!r}")
    if not path.parent.is_dir():
        raise VisionError(f"--out {path}: the directory {path.parent} does not exist")
    figs = _draw_sheet(robot, floor, board)
    if path.suffix.lower() == ".png":
        pages = [path.with_name(f"{path.stem}-{k}{path.suffix}") for k in range(1, len(figs) + 1)]
        for fig, page in zip(figs, pages, strict=True):
            fig.savefig(page, dpi=300)
        return pages
    from matplotlib.backends.backend_pdf import PdfPages

    with PdfPages(path) as pdf:
        for fig in figs:
            pdf.savefig(fig)
    return [path]


def mass_g(
    robot: RobotMarkers, gsm: float = 250.0, post_g: float = 0.075, glue_g: float = 0.03
) -> float:
    """What the cards add to the robot: each card of `gsm` card stock, its post (a 15-mm length
    of 2-mm carbon rod, 1.6 g/cm3) and glue."""
    return len(robot.ids) * ((robot.card_mm / 1000) ** 2 * gsm + post_g + glue_g)


__all__ = [
    "CharucoSpec",
    "FloorMarkers",
    "RobotMarkers",
    "check_ids",
    "marker_image",
    "mass_g",
    "write_sheet",
]
