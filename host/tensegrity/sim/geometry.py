"""The six-bar tensegrity's geometry, shared by every simulator model: Skelton's TR-6
(expanded octahedron), six struts of length L in three parallel pairs, one pair along each
axis, strut ends at the cyclic permutations of (0, +-L/4, +-L/2); 24 springs, each end to its
four nearest ends on non-parallel struts; and the small vector helpers the MJCF writers use.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

#: the struts that carry a motor, one per axis pair
MOTOR_STRUTS = (0, 2, 4)


def nodes(strut_length: float) -> np.ndarray:
    """The 12 strut ends, (12, 3); strut k joins ends 2k and 2k + 1."""
    a, b = strut_length / 4, strut_length / 2
    ends = []
    for sa in (a, -a):
        ends += [(0.0, sa, -b), (0.0, sa, b)]  # struts 0, 1 along z
    for sa in (a, -a):
        ends += [(-b, 0.0, sa), (b, 0.0, sa)]  # struts 2, 3 along x
    for sa in (a, -a):
        ends += [(sa, -b, 0.0), (sa, b, 0.0)]  # struts 4, 5 along y
    return np.array(ends)


def springs(strut_length: float) -> list[tuple[int, int]]:
    """The 24 springs as end-index pairs: each end to its 4 nearest ends on non-parallel struts."""
    p = nodes(strut_length)
    pairs = []
    for i, j in itertools.combinations(range(12), 2):
        if i // 4 == j // 4:
            continue  # same strut, or the parallel strut of its pair: no spring
        pairs.append((float(np.linalg.norm(p[i] - p[j])), i, j))
    pairs.sort()
    shortest = pairs[0][0]
    out = [(i, j) for d, i, j in pairs if d < shortest * 1.01]
    if len(out) != 24:
        raise RuntimeError(f"TR-6 geometry gave {len(out)} springs, expected 24")
    return out


def resting_nodes(strut_length: float) -> np.ndarray:
    """The ends turned so that the robot rests on a spring triangle (normal (1,1,1) down)."""
    n = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)
    target = np.array([0.0, 0.0, -1.0])
    v = np.cross(n, target)
    c = float(np.dot(n, target))
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    R = np.eye(3) + vx + vx @ vx / (1 + c)
    return nodes(strut_length) @ R.T


def fmt(v: np.ndarray | tuple[float, ...]) -> str:
    """A vector as MJCF writes it: space-separated, 6 significant digits."""
    return " ".join(f"{x:.6g}" for x in v)


def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternion rotating +z onto direction."""
    d = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c > 1 - 1e-12:
        return np.array([1.0, 0, 0, 0])
    if c < -1 + 1e-12:
        return np.array([0.0, 1, 0, 0])
    axis = np.cross(z, d)
    axis /= np.linalg.norm(axis)
    half = math.acos(c) / 2
    return np.r_[math.cos(half), math.sin(half) * axis]


def planar_yaw(p0: np.ndarray, p: np.ndarray) -> float:
    """The rotation about z that best maps points p0 onto p (both centred), in rad (2-D Kabsch)."""
    a = p0[:, :2] - p0[:, :2].mean(0)
    b = p[:, :2] - p[:, :2].mean(0)
    s = float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum())
    c = float((a * b).sum())
    return math.atan2(s, c)
