"""Grasp-rectangle geometry: the one convention of this code base (numpy only).

A grasp rectangle is ``(cx, cy, w, h, theta)`` in image pixels:

* x points right and y points down (image convention);
* ``theta`` is in radians, counter-clockwise *as seen on the screen*, so the
  gripper's opening direction is ``u = (cos theta, -sin theta)``;
* ``w`` is the gripper opening (the length along ``u``) and ``h`` the jaw
  (finger plate) size, along ``v = (-sin theta, -cos theta)``;
* ``theta`` and ``theta + pi`` are the same grasp, so angles are wrapped to
  ``[-pi/2, pi/2)``.

Corners follow Cornell's order: ``p0 -> p1`` is an opening edge (length ``w``)
and ``p1 -> p2`` a jaw edge (length ``h``).  Dataset-specific conventions are
converted in their loaders (``grasp.data``) and nowhere else.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "wrap_angle",
    "angle_diff",
    "to_corners",
    "from_corners",
    "polygon_area",
    "rect_intersection_area",
    "rect_iou",
    "rect_area",
]

HALF_PI = np.pi / 2
# Relative tolerance for "point lies inside or on the boundary" tests.
_INSIDE_RTOL = 1e-9
# Corner signs of ``to_corners`` along (u, v): the corners of a rectangle in its own frame.
_SIGNS_U = np.array([-1.0, 1.0, 1.0, -1.0])
_SIGNS_V = np.array([-1.0, -1.0, 1.0, 1.0])
_NEXT_CORNER = np.array([1, 2, 3, 0])
_SIDES = np.array([-1.0, 1.0])


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles (radians) to ``[-pi/2, pi/2)``; ``theta`` and ``theta+pi`` coincide."""
    wrapped = np.mod(np.asarray(theta, dtype=np.float64) + HALF_PI, np.pi) - HALF_PI
    # np.mod(-tiny, pi) rounds to pi, which would give +pi/2 for angles just below -pi/2.
    return wrapped - np.pi * (wrapped >= HALF_PI)


def angle_diff(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Absolute difference of grasp angles modulo pi, in ``[0, pi/2]``."""
    d = np.abs(wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))
    return np.minimum(d, np.pi - d)


def _axes(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit opening axis ``u`` and jaw axis ``v``, each (..., 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c, -s], axis=-1), np.stack([-s, -c], axis=-1)


def to_corners(rects: np.ndarray) -> np.ndarray:
    """Rectangles (N, 5) -> corners (N, 4, 2) in Cornell order."""
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    u, v = _axes(r[:, 4])
    c = r[:, None, 0:2]
    hw = (r[:, 2] / 2)[:, None, None] * u[:, None, :]
    hh = (r[:, 3] / 2)[:, None, None] * v[:, None, :]
    return c + _SIGNS_U[None, :, None] * hw + _SIGNS_V[None, :, None] * hh


def from_corners(corners: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) in Cornell order, either winding -> rectangles (N, 5).

    The centre is the mean of the corners, ``w = |p1 - p0|`` (the opening edge),
    ``h = |p2 - p1|`` and ``theta`` the direction of ``p0 -> p1``.
    """
    p = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    centre = p.mean(axis=1)
    d01 = p[:, 1] - p[:, 0]
    w = np.linalg.norm(d01, axis=1)
    h = np.linalg.norm(p[:, 2] - p[:, 1], axis=1)
    theta = wrap_angle(np.arctan2(-d01[:, 1], d01[:, 0]))
    return np.column_stack([centre, w, h, theta])


def rect_area(rects: np.ndarray) -> np.ndarray:
    """Areas (N,) of rectangles (N, 5)."""
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    return np.abs(r[:, 2] * r[:, 3])


def polygon_area(points: np.ndarray) -> np.ndarray:
    """Shoelace area (...,) of closed polygons given as ordered vertices (..., K, 2)."""
    return _shoelace(points[..., 0], points[..., 1])


def _shoelace(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Area (...,) of closed polygons with ordered vertex coordinates x, y (..., K)."""
    nxt = np.roll(np.arange(x.shape[-1]), -1)
    return 0.5 * np.abs((x * y[..., nxt] - x[..., nxt] * y).sum(-1))


def _corners_in_frame(r: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners of rectangles ``r`` (N, 5) in the own frame (x along u, y along v) of ``frame`` (N, 5): x, y (N, 4)."""
    cf, sf = np.cos(frame[:, 4]), np.sin(frame[:, 4])
    cr, sr = np.cos(r[:, 4]), np.sin(r[:, 4])
    dx, dy = r[:, 0] - frame[:, 0], r[:, 1] - frame[:, 1]
    lx, ly = dx * cf - dy * sf, -dx * sf - dy * cf  # centre (d.u, d.v)
    cos, sin = cr * cf + sr * sf, sr * cf - cr * sf  # relative rotation theta_r - theta_f
    hu, hv = r[:, 2:3] / 2 * _SIGNS_U, r[:, 3:4] / 2 * _SIGNS_V  # (N, 4)
    return (lx[:, None] + hu * cos[:, None] - hv * sin[:, None],
            ly[:, None] + hu * sin[:, None] + hv * cos[:, None])


def _convex_hull_area(x: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Area (N,) of the convex polygon whose vertices are the valid points (x, y), each (N, P), of each row."""
    count = valid.sum(axis=1)
    n = np.maximum(count, 1)
    x, y = np.where(valid, x, 0.0), np.where(valid, y, 0.0)
    dx, dy = x - (x.sum(1) / n)[:, None], y - (y.sum(1) / n)[:, None]
    # Invalid points sort last and are then replaced by the last valid one (zero-area repeats).
    order = np.argsort(np.where(valid, np.arctan2(dy, dx), np.inf), axis=1)
    rows = np.arange(len(x))[:, None]
    last = np.maximum(count - 1, 0)[:, None]
    order = np.where(np.arange(x.shape[1])[None, :] <= last, order, order[rows, last])
    dx, dy = dx[rows, order], dy[rows, order]
    return np.where(count >= 3, _shoelace(dx, dy), 0.0)


def rect_intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact intersection area (N,) of rectangle pairs (N, 5), (N, 5), elementwise.

    Worked in the frame of ``a``, where it is the box ``|x| <= w/2, |y| <= h/2``:
    the intersection is the convex hull of the corners of each rectangle inside
    the other and the crossings of ``b``'s edges with the box's four lines.
    """
    ra = np.asarray(a, dtype=np.float64).reshape(-1, 5)
    rb = np.asarray(b, dtype=np.float64).reshape(-1, 5)
    ha, hb = np.abs(ra[:, 2:4]) / 2, np.abs(rb[:, 2:4]) / 2  # half sizes (N, 2)
    tol = (_INSIDE_RTOL * np.maximum(np.maximum(ha.max(1), hb.max(1)), 1e-12))[:, None]
    ax, ay = ha[:, 0:1], ha[:, 1:2]
    bx, by = _corners_in_frame(rb, ra)  # b's corners in a's frame
    in_a = (np.abs(bx) <= ax + tol) & (np.abs(by) <= ay + tol)
    ox, oy = _corners_in_frame(ra, rb)  # a's corners in b's frame
    in_b = (np.abs(ox) <= hb[:, 0:1] + tol) & (np.abs(oy) <= hb[:, 1:2] + tol)
    # crossings of b's edges (p0 -> p1) with the lines x = -w/2, w/2 and y = -h/2, h/2 of a
    x0, y0 = bx[:, :, None], by[:, :, None]  # (N, 4, 1)
    dx, dy = bx[:, _NEXT_CORNER, None] - x0, by[:, _NEXT_CORNER, None] - y0
    line_x = (ax * _SIDES)[:, None, :]  # (N, 1, 2)
    line_y = (ay * _SIDES)[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx, ty = (line_x - x0) / dx, (line_y - y0) / dy  # (N, 4, 2); inf/nan for parallel edges
        yx, xy = y0 + tx * dy, x0 + ty * dx
    tol3 = tol[:, :, None]
    ok_x = (tx >= -_INSIDE_RTOL) & (tx <= 1 + _INSIDE_RTOL) & (np.abs(yx) <= ay[:, :, None] + tol3)
    ok_y = (ty >= -_INSIDE_RTOL) & (ty <= 1 + _INSIDE_RTOL) & (np.abs(xy) <= ax[:, :, None] + tol3)
    n = len(ra)
    x = np.concatenate([bx, _SIGNS_U * ax, np.broadcast_to(line_x, (n, 4, 2)).reshape(n, 8), xy.reshape(n, 8)], 1)
    y = np.concatenate([by, _SIGNS_V * ay, yx.reshape(n, 8), np.broadcast_to(line_y, (n, 4, 2)).reshape(n, 8)], 1)
    ok = np.concatenate([in_a, in_b, ok_x.reshape(n, 8), ok_y.reshape(n, 8)], 1)
    return _convex_hull_area(x, y, ok)


def rect_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact oriented-rectangle IoU (N,) of pairs (N, 5), (N, 5); 0 where the union is empty."""
    ra = np.asarray(a, dtype=np.float64).reshape(-1, 5)
    rb = np.asarray(b, dtype=np.float64).reshape(-1, 5)
    ra, rb = np.broadcast_arrays(ra, rb)
    inter = rect_intersection_area(ra, rb)
    union = rect_area(ra) + rect_area(rb) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
