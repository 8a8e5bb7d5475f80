"""The robot's pose from its cards, with struts that roll.

Each card rides on a post at the middle of its strut. A strut is held only at its ends, by
springs hooked on its axis, so it turns about its own axis as it pleases (in the simulator the
motor struts roll by 90-180 degrees in a 3-s gait): a card fixes its strut's middle and axis
in the robot's frame, but not its own turn about that axis. The fit therefore has, besides
the robot's pose, one roll angle per visible card: the robot's six degrees of freedom and a
card's one are fitted to its four corners (eight numbers) by Gauss-Newton on the reprojection
error, with the height prior of locate.py. Two cards fix the pose; one card fixes a strut's
middle and axis, and the robot's turn about that strut is taken from the last pose (or, for a
robot at rest and not seen before, from its lying on one of its faces).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from . import load_cv2
from .markers import RobotMarkers

#: a foot's centre is known to about this (px): the ends of a soft robot are where the springs
#: put them, a few mm from the TR-6's ideal
FOOT_PX = 2.0

#: how far from lying on a face a robot at rest can be (its feet sink, its springs sag)
REST_TOLERANCE = math.radians(12)


@dataclass(frozen=True)
class StrutFit:
    """x_camera = R x_robot + t (m); the roll of each visible card's strut (rad); rms px."""

    R: np.ndarray
    t: np.ndarray
    rolls: dict[int, float]
    rms_px: float
    ids: tuple[int, ...]
    #: the covariance of (rotation vector, t) from the fit (6, 6), or None if not known
    cov: np.ndarray | None = None


#: a foot is taken only when its nearest blob is clearly nearer than any other candidate: the
#: second candidate (another blob for the same end, another end for the same blob) at least
#: this far (px) and twice as far; an end that could be either of two feet is left out, never
#: guessed
AMBIGUOUS_PX = 3.0


class StrutModel:
    """The cards' corners in the robot's frame as functions of their struts' roll."""

    def __init__(self, markers: RobotMarkers) -> None:
        self.markers = markers
        self.ends = markers.ends()
        self.lift = markers.lift_mm / 1000
        self.half = markers.marker_mm / 2000
        t = math.radians(markers.turn_deg)
        self.cos_t, self.sin_t = math.cos(t), math.sin(t)
        self.cards = {}  # marker id -> (strut middle, axis, rest normal, across), strut, offset
        self.strut = {}
        self.offset = {}
        for j, marker_id in enumerate(markers.ids):
            k, offset = markers.strut_of(j)
            a, b = self.ends[2 * k], self.ends[2 * k + 1]
            M = (a + b) / 2
            A = (b - a) / np.linalg.norm(b - a)
            N = M / np.linalg.norm(M)
            self.cards[marker_id] = (M, A, N, np.cross(N, A))
            self.strut[marker_id] = k
            self.offset[marker_id] = offset

    def corners(self, marker_id: int, roll: float) -> np.ndarray:
        """The card's corners (4, 3) in the robot's frame with its strut rolled by roll."""
        M, A, N, C = self.cards[marker_id]
        n = math.cos(roll) * N + math.sin(roll) * C
        c = math.cos(roll) * C - math.sin(roll) * N
        u = self.cos_t * A + self.sin_t * c
        v = -self.sin_t * A + self.cos_t * c
        centre = M + self.offset[marker_id] * A + self.lift * n
        h = self.half
        return np.array(
            [
                centre + h * (-u + v),
                centre + h * (u + v),
                centre + h * (u - v),
                centre + h * (-u - v),
            ]
        )

    def roll_of(self, marker_id: int, n_robot: np.ndarray) -> float:
        """The roll that turns the card's normal to n_robot (in the robot's frame)."""
        M, A, N, C = self.cards[marker_id]
        return math.atan2(float(n_robot @ C), float(n_robot @ N))

    def card_in_camera(self, marker_id: int, R_card: np.ndarray, t_card: np.ndarray):
        """From a card's own pose in the camera: its strut's middle and axis there."""
        n = R_card[:, 2]
        along = R_card @ np.array([self.cos_t, -self.sin_t, 0.0])
        return t_card - self.lift * n - self.offset[marker_id] * along, along, n


def _square(half: float) -> np.ndarray:
    return np.array(
        [[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]], dtype=np.float64
    )


def _rodrigues(v) -> np.ndarray:
    return load_cv2().Rodrigues(np.asarray(v, dtype=np.float64).reshape(3, 1))[0]


def _kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """R, t minimising |R P + t - Q| over rows; and the rms residual."""
    pc, qc = P.mean(0), Q.mean(0)
    H = (P - pc).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    t = qc - R @ pc
    return R, t, float(np.sqrt(np.mean(np.sum((P @ R.T + t - Q) ** 2, axis=1))))


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    return _rodrigues(axis / np.linalg.norm(axis) * angle)


class StrutFitter:
    def __init__(self, markers: RobotMarkers, calib) -> None:
        self.model = StrutModel(markers)
        self.calib = calib
        self.cv2 = load_cv2()
        self.faces = markers.face_normals()
        self.square = _square(self.model.half)
        # the feet's centres: the strut ends (the screw head's centre, as the simulator has it)
        self.ends_at_feet = self.model.ends
        self.foot_m = markers.foot_mm / 1000

    # the feet
    def match_feet(self, blobs: np.ndarray, R: np.ndarray, t: np.ndarray, gate_px: float = 10.0):
        """The ends of the robot turned by (R, t) matched to the bright round blobs of the
        frame nearest to where they would be seen: (end indices, pixels), or None. Only
        unambiguous pairs count: an end whose nearest blob is nearly as near another end, or
        that has a second blob nearly as near, is left out (a wrong pairing gives a pose
        that fits and is wrong)."""
        if blobs is None or len(blobs) == 0:
            return None
        p = self._project(self.ends_at_feet, self.cv2.Rodrigues(R)[0].ravel(), t)
        d = np.linalg.norm(p[:, None, :] - blobs[None, :, :], axis=2)
        idx, px = [], []
        for i in range(d.shape[0]):
            j = int(np.argmin(d[i]))
            d1 = d[i, j]
            if d1 >= gate_px:
                continue
            others = np.r_[np.delete(d[i], j), np.delete(d[:, j], i)]
            if others.size and others.min() < max(2 * d1, d1 + AMBIGUOUS_PX):
                continue
            idx.append(i)
            px.append(blobs[j])
        if len(idx) < 3:
            return None
        return np.array(idx), np.array(px)

    # the pieces
    def _project(self, X: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
        p, _ = self.cv2.projectPoints(
            X, rvec.reshape(3, 1), tvec.reshape(3, 1), self.calib.K, self.calib.dist
        )
        return p.reshape(-1, 2)

    def _ippe(self, img: np.ndarray):
        cv2 = self.cv2
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
            self.square, img, self.calib.K, self.calib.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        return [
            (_rodrigues(r), np.asarray(t, float).ravel())
            for r, t in zip(rvecs, tvecs, strict=False)
        ]

    def _struts(self, ids) -> list[int]:
        """The struts of the cards ids, each once, in order: one roll unknown each."""
        return list(dict.fromkeys(self.model.strut[i] for i in ids))

    def _residuals(self, x, ids, seen, prior, anchor, feet=None):
        struts = self._struts(ids)
        rvec, tvec = x[:3], x[3:6]
        roll = {k: x[6 + n] for n, k in enumerate(struts)}
        r = []
        if ids:
            X = np.concatenate([self.model.corners(i, roll[self.model.strut[i]]) for i in ids])
            img = np.concatenate([seen[i] for i in ids])
            r.append((self._project(X, rvec, tvec) - img).ravel())
        if feet is not None:  # (end index, pixel) of each end matched to a foot in the frame
            idx, px = feet
            r.append(((self._project(self.ends_at_feet[idx], rvec, tvec) - px) / FOOT_PX).ravel())
        if prior is not None:
            r.append([prior.px / prior.sigma * (prior.height(tvec) - prior.z0)])
        if anchor is not None:  # a lone card: held near the last pose where it cannot see
            x0, scale = anchor
            r.append((x[:6] - x0) * scale)
        return np.concatenate(r)

    def _solve(self, x, ids, seen, prior, anchor=None, iterations: int = 10, feet=None):
        """Levenberg-Marquardt with a numerical Jacobian (at most 12 unknowns)."""
        lam = 1e-3
        r = self._residuals(x, ids, seen, prior, anchor, feet)
        cost = r @ r
        for _ in range(iterations):
            J = self._jacobian(x, r, ids, seen, prior, anchor, feet)
            JtJ = J.T @ J
            g = J.T @ r
            while True:
                step = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-12), -g)
                x_new = x + step
                r_new = self._residuals(x_new, ids, seen, prior, anchor, feet)
                c_new = r_new @ r_new
                if c_new < cost:
                    x, r, cost = x_new, r_new, c_new
                    lam = max(lam / 10, 1e-7)
                    break
                lam *= 10
                if lam > 1e6:
                    return x, r
            if np.abs(step).max() < 1e-8:
                break
        return x, r

    def _jacobian(self, x, r, ids, seen, prior, anchor, feet) -> np.ndarray:
        """The residuals' Jacobian at x (r: the residuals there), by forward differences."""
        eps = np.r_[[1e-6] * 3, [1e-7] * 3, [1e-6] * (x.size - 6)]
        J = np.empty((r.size, x.size))
        for j in range(x.size):
            dx = np.zeros_like(x)
            dx[j] = eps[j]
            J[:, j] = (self._residuals(x + dx, ids, seen, prior, anchor, feet) - r) / eps[j]
        return J

    def _covariance(self, x, ids, seen, prior, anchor=None, feet=None) -> np.ndarray:
        """The covariance of the pose (rotation vector, t) at the solution x: the inverse of
        the Gauss-Newton normal matrix, scaled by the residuals' variance where they exceed
        their nominal size (1 px a card corner, FOOT_PX a foot)."""
        r = self._residuals(x, ids, seen, prior, anchor, feet)
        J = self._jacobian(x, r, ids, seen, prior, anchor, feet)
        dof = max(r.size - x.size, 1)
        scale = max(1.0, float(r @ r) / dof)
        try:
            cov = np.linalg.inv(J.T @ J) * scale
        except np.linalg.LinAlgError:
            return np.full((6, 6), np.inf)
        return cov[:6, :6]

    def _x(self, R, t, rolls) -> np.ndarray:
        return np.r_[self.cv2.Rodrigues(R)[0].ravel(), t, rolls]

    def _finish(self, x, r, ids) -> StrutFit:
        n_img = 8 * len(ids)
        rms = float(np.sqrt(np.mean(r[:n_img] ** 2))) if n_img else 0.0
        rolls = {k: float(x[6 + n]) for n, k in enumerate(self._struts(ids))}
        return StrutFit(_rodrigues(x[:3]), x[3:6].copy(), rolls, rms, tuple(ids))

    def _rolls(self, ids, per_card: list[float]) -> list[float]:
        """One roll per strut (the first of its cards' estimates)."""
        by_strut: dict[int, float] = {}
        for i, r in zip(ids, per_card, strict=False):
            by_strut.setdefault(self.model.strut[i], r)
        return [by_strut[k] for k in self._struts(ids)]

    # the candidates
    def _from_cards(self, ids, seen):
        """Poses from two or more cards: each card's two mirror poses give its strut's middle
        and axis; the combination whose struts fit the robot best, by Kabsch."""
        options = []
        for i in ids:
            options.append([self.model.card_in_camera(i, R, t) for R, t in self._ippe(seen[i])])
        best = []
        for combo in itertools.product(*options):
            P, Q = [], []
            for i, (m, a, _n) in zip(ids, combo, strict=False):
                M, A, N, C = self.model.cards[i]
                P += [M, M + 0.03 * A]
                Q += [m, m + 0.03 * a]
            R, t, res = _kabsch(np.array(P), np.array(Q))
            rolls = [
                self.model.roll_of(i, R.T @ n) for i, (m, a, n) in zip(ids, combo, strict=False)
            ]
            best.append((res, R, t, rolls))
        best.sort(key=lambda b: b[0])
        return best[:2]

    def _fit_with_feet(self, ids, seen, prior, last, blobs, max_rms_px, gate_px=10.0):
        """From the last pose: the feet found near where it puts them, and the cards seen."""
        feet = self.match_feet(blobs, last.R, last.t, gate_px)
        if feet is None or len(feet[0]) + 2 * len(ids) < 4:
            return None
        struts = self._struts(ids)
        x0 = self._x(last.R, last.t, [last.rolls.get(k, 0.0) for k in struts])
        anchor = (x0[:6], np.r_[[1 / 0.5] * 3, [1 / 0.05] * 3])
        x, r = self._solve(x0, ids, seen, prior, anchor, feet=feet)
        fit = self._finish(x, r, ids)
        # the feet again from the new pose (a foot may have been matched to a neighbour)
        feet = self.match_feet(blobs, fit.R, fit.t, gate_px=6.0)
        if feet is None or len(feet[0]) + 2 * len(ids) < 4:
            return None
        x, r = self._solve(x, ids, seen, prior, anchor, feet=feet)
        n_img = 8 * len(ids)
        card_rms = float(np.sqrt(np.mean(r[:n_img] ** 2))) if ids else 0.0
        foot_res = r[n_img : n_img + 2 * len(feet[0])] * FOOT_PX
        foot_rms = float(np.sqrt(np.mean(foot_res**2)))
        if card_rms > max_rms_px or foot_rms > 2 * FOOT_PX:
            return None
        rolls = {k: float(x[6 + n]) for n, k in enumerate(struts)}
        for k, v in last.rolls.items():
            rolls.setdefault(k, v)  # a strut not seen keeps its last roll
        return StrutFit(
            _rodrigues(x[:3]),
            x[3:6].copy(),
            rolls,
            max(card_rms, foot_rms),
            tuple(ids) + tuple(f"foot{i}" for i in feet[0]),
            self._covariance(x, ids, seen, prior, None, feet),
        )

    def _lone_at_rest(self, i, seen, prior):
        """One card of a robot lying still: of the poses that put its strut where the card
        says, those that lie on a face at the resting height; one, or none if not clear."""
        M, A, N, C = self.model.cards[i]
        down_floor = prior.floor_R @ np.array([0.0, 0.0, -1.0])  # the floor's down, in camera
        found = []
        for R_card, t_card in self._ippe(seen[i]):
            m, a, n = self.model.card_in_camera(i, R_card, t_card)
            # a rotation taking A to a, then every turn about a
            v = np.cross(A, a)
            s, c = np.linalg.norm(v), float(A @ a)
            R0 = np.eye(3) if s < 1e-9 else _rot_about(v, math.atan2(s, c))
            for psi in np.radians(np.arange(0, 360, 2.0)):
                R = _rot_about(a, psi) @ R0
                t = m - R @ M
                down = R.T @ down_floor
                rest = math.acos(min(1.0, float((self.faces @ down).max())))
                dz = abs(prior.height(t) - prior.z0)
                if rest < REST_TOLERANCE and dz < 0.01:
                    found.append((rest + dz / 0.01 * REST_TOLERANCE, psi, R, t, n))
        if not found:
            return None
        found.sort(key=lambda f: f[0])
        best = found[0]
        for f in found[1:]:
            if np.degrees(_angle(f[2], best[2])) > 20 and f[0] < 2 * best[0]:
                return None  # two resting poses explain the card: no pose
        _, _, R, t, n = best
        return R, t, [self.model.roll_of(i, R.T @ n)]

    def fit(
        self,
        seen: dict[int, np.ndarray],
        prior,
        last: StrutFit | None,
        max_rms_px: float = 2.5,
        blobs: np.ndarray | None = None,
        gate_px: float = 10.0,
    ) -> StrutFit | None:
        ids = [i for i in self.model.cards if i in seen]
        if last is not None and blobs is not None:
            fit = self._fit_with_feet(ids, seen, prior, last, blobs, max_rms_px, gate_px)
            if fit is not None:
                return fit
        while ids:
            starts = []
            anchor = None
            struts = self._struts(ids)
            if len(struts) >= 2:
                starts = [
                    (R, t, self._rolls(ids, rolls))
                    for _, R, t, rolls in self._from_cards(ids, seen)
                ]
            if last is not None:
                starts.append((last.R, last.t, [last.rolls.get(k, 0.0) for k in struts]))
                if len(struts) == 1:
                    anchor = (self._x(last.R, last.t, [])[:6], np.r_[[1 / 0.3] * 3, [1 / 0.02] * 3])
            elif len(struts) == 1 and prior is not None:
                lone = self._lone_at_rest(ids[0], seen, prior)
                if lone is None:
                    return None
                starts.append(lone)
            results = []
            for R, t, rolls in starts:
                x, r = self._solve(self._x(R, t, rolls), ids, seen, prior, anchor)
                if x[5] <= 0:
                    continue
                results.append((float(r @ r), x, r))
            if not results:
                return None
            results.sort(key=lambda s: s[0])
            _, x, r = results[0]
            fit = self._finish(x, r, ids)
            if fit.rms_px <= max_rms_px:
                from dataclasses import replace

                return replace(fit, cov=self._covariance(x, ids, seen, prior, anchor))
            if len(ids) < 2:
                return None
            per_card = np.sqrt((r[: 8 * len(ids)] ** 2).reshape(len(ids), 8).mean(1))
            ids.pop(int(np.argmax(per_card)))  # the card that disagrees most goes
        return None


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return math.acos(max(-1.0, min(1.0, c)))
