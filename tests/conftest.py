"""Shared fixtures: the real Cornell crops (skipped when absent) and reference rectangle pairs."""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from grasp import manifest
from grasp.geometry import to_corners

# ../shared/data/cornell-crops beside the repository (5112 real 224x224 Cornell crops).
CORNELL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cornell-crops"

CORNELL_MISSING = f"real Cornell crops not found at {CORNELL} (expected in ../shared/data)"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "requires_cornell: needs ../shared/data/cornell-crops, else skipped")


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("requires_cornell") and not CORNELL.is_dir():
        pytest.skip(CORNELL_MISSING)


@pytest.fixture(scope="session")
def cornell_root() -> Path:
    """The real Cornell crops directory; the test is skipped (with the reason) when it is absent."""
    if not CORNELL.is_dir():
        pytest.skip(CORNELL_MISSING)
    return CORNELL

@pytest.fixture(scope="session")
def shipped_multigrasp(tmp_path_factory) -> Path:
    """The shipped multi-grasp ONNX file (``multi`` in the manifest), or a contract-conforming stand-in."""
    if manifest.has_manifest(manifest.SHIPPED_MODELS_DIR):
        return manifest.load().path("multi")
    from service.standin import write_standin_models

    out = tmp_path_factory.mktemp("standin")
    write_standin_models(out)
    return out / "multigrasp.onnx"


@pytest.fixture(scope="session")
def tool_scenes(tmp_path_factory) -> Path:
    """A tiny rendered tool-scene root (``sim.tool_scenes``): 4 ``train`` and 2 ``heldout`` scenes."""
    from sim.tool_scenes import ToolSceneConfig, write_dataset

    root = tmp_path_factory.mktemp("toolscenes")
    cfg = ToolSceneConfig(tools=(1, 2), distractors=(0, 1))
    write_dataset(root, "train", 4, cfg, progress=False)
    write_dataset(root, "heldout", 2, cfg, progress=False)
    return root


PAIRS_PER_KIND = 1000
PAIR_SEED = 20240601
# Pythagorean directions (a, b, c), a^2 + b^2 = c^2: rectangles along them have integer corners.
PYTHAGOREAN = ((1, 0, 1), (0, 1, 1), (3, 4, 5), (4, 3, 5), (5, 12, 13), (12, 5, 13), (8, 15, 17), (7, 24, 25),
               (20, 21, 29))

# kind -> (a (N, 5), b (N, 5), polygon corners of a (N, 4, 2), of b (N, 4, 2)) for the reference.
RectPairs = dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def _shift(r: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """Rectangles (N, 5) moved by du along their opening axis u and dv along their jaw axis v."""
    c, s = np.cos(r[:, 4]), np.sin(r[:, 4])
    out = r.copy()
    out[:, 0] += du * c - dv * s
    out[:, 1] += -du * s - dv * c
    return out


def _float_pairs(rng: np.random.Generator, n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pairs from float parameters: generic ones and degenerate ones (up to rounding of the corners)."""

    def rects(m: int) -> np.ndarray:
        return np.column_stack([rng.uniform(0, 100, m), rng.uniform(0, 100, m), rng.uniform(1, 60, m),
                                rng.uniform(1, 60, m), rng.uniform(-np.pi / 2, np.pi / 2, m)])

    a = rects(n)
    half = n // 2
    pairs = {"random": (a, rects(n))}
    near = rects(n)
    near[:, :2] = a[:, :2] + rng.normal(0, 15, (n, 2))
    pairs["overlapping"] = (a, near)
    b = a.copy()
    b[:, 2:4] = rng.uniform(1, 60, (n, 2))
    along_u = _shift(b, (a[:, 2] + b[:, 2]) / 2, rng.uniform(-0.5, 0.5, n) * a[:, 3])
    along_v = _shift(b, rng.uniform(-0.5, 0.5, n) * a[:, 2], (a[:, 3] + b[:, 3]) / 2)
    pairs["shared_edge"] = (a, np.concatenate([along_u[:half], along_v[half:]]))
    pairs["shared_corner"] = (a, _shift(b, (a[:, 2] + b[:, 2]) / 2, (a[:, 3] + b[:, 3]) / 2))
    # b strictly inside a (b's circumradius + offset below a's inradius), any angle; half swapped.
    inner = a.copy()
    inradius = np.minimum(a[:, 2], a[:, 3]) / 2
    radius = inradius * rng.uniform(0.1, 0.95, n)
    phi = rng.uniform(0.1, np.pi / 2 - 0.1, n)
    inner[:, 2], inner[:, 3] = 2 * radius * np.cos(phi), 2 * radius * np.sin(phi)
    inner[:, 4] = rng.uniform(-np.pi / 2, np.pi / 2, n)
    offset = (inradius - radius) * rng.uniform(0, 0.99, n)
    ang = rng.uniform(0, 2 * np.pi, n)
    inner[:, 0] += offset * np.cos(ang)
    inner[:, 1] += offset * np.sin(ang)
    pairs["nested"] = (np.concatenate([a[:half], inner[half:]]), np.concatenate([inner[:half], a[half:]]))
    pairs["identical"] = (a, a.copy())
    same = a.copy()
    same[:half, 4] += np.pi  # theta + pi: the same rectangle
    same[half:, 2], same[half:, 3] = a[half:, 3], a[half:, 2]  # w, h swapped and turned by 90 degrees
    same[half:, 4] += np.pi / 2
    pairs["same_set"] = (a, same)
    far = rects(n)
    reach = (np.hypot(a[:, 2], a[:, 3]) + np.hypot(far[:, 2], far[:, 3])) / 2
    far[:, 0] = a[:, 0] + reach * rng.uniform(1.01, 3, n)
    pairs["disjoint"] = (a, far)
    return pairs


def _lattice_rects(rng: np.random.Generator, n: int, direction: np.ndarray | None = None):
    """Rectangles along Pythagorean directions with integer corners.

    Returns the parameters (n, 5), the exact integer corners (n, 4, 2), the integer axis
    vectors U, V (n, 2) (|U| = |V| = c) and the half sizes m, n in units of c.
    """
    idx = rng.integers(0, len(PYTHAGOREAN), n) if direction is None else direction
    trip = np.array(PYTHAGOREAN)[idx]
    a, b, c = trip[:, 0], trip[:, 1] * rng.choice([-1, 1], n), trip[:, 2]
    big_u = np.column_stack([a, -b])  # c * (cos t, -sin t)
    big_v = np.column_stack([-b, -a])  # c * (-sin t, -cos t)
    hm, hn = rng.integers(1, 5, n), rng.integers(1, 5, n)
    centre = rng.integers(-40, 40, (n, 2))
    corners = np.stack([centre - hm[:, None] * big_u - hn[:, None] * big_v,
                        centre + hm[:, None] * big_u - hn[:, None] * big_v,
                        centre + hm[:, None] * big_u + hn[:, None] * big_v,
                        centre - hm[:, None] * big_u + hn[:, None] * big_v], 1)
    rects = np.column_stack([centre, 2 * hm * c, 2 * hn * c, np.arctan2(b, a)]).astype(np.float64)
    return rects, corners.astype(np.float64), big_u, big_v, hm, hn, idx


def _lattice_pairs(rng: np.random.Generator, n: int) -> RectPairs:
    """Pairs with exactly representable (integer) corners: exact touching, identical, collinear edges."""
    ra, ca, big_u, big_v, hm, hn, idx = _lattice_rects(rng, n)
    pairs: RectPairs = {}

    def partner(shift: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """A rectangle on a's axes with new half sizes (mb, nb), its centre at a's + shift(mb, nb)."""
        rb, *_ = _lattice_rects(rng, n, idx)
        rb[:, 4] = ra[:, 4]
        c = np.array(PYTHAGOREAN)[idx][:, 2]
        mb, nb = rb[:, 2] / (2 * c), rb[:, 3] / (2 * c)
        centre = ra[:, :2] + shift(mb, nb)
        rb[:, :2] = centre
        cb = np.stack([centre - mb[:, None] * big_u - nb[:, None] * big_v,
                       centre + mb[:, None] * big_u - nb[:, None] * big_v,
                       centre + mb[:, None] * big_u + nb[:, None] * big_v,
                       centre - mb[:, None] * big_u + nb[:, None] * big_v], 1)
        return rb, cb

    sign = rng.choice([-1, 1], (n, 2))
    jaw_slide = rng.uniform(-1, 1, n)
    half = n // 2

    def edge_shift(mb, nb):
        slide_v = np.round(jaw_slide * (hn + nb - 1))[:, None]
        slide_u = np.round(jaw_slide * (hm + mb - 1))[:, None]
        along_u = sign[:, :1] * (hm + mb)[:, None] * big_u + slide_v * big_v
        along_v = slide_u * big_u + sign[:, 1:] * (hn + nb)[:, None] * big_v
        return np.concatenate([along_u[:half], along_v[half:]])

    pairs["lattice_shared_edge"] = (ra, ca, *partner(edge_shift))
    pairs["lattice_shared_corner"] = (ra, ca, *partner(
        lambda mb, nb: sign[:, :1] * (hm + mb)[:, None] * big_u + sign[:, 1:] * (hn + nb)[:, None] * big_v))
    pairs["lattice_overlapping"] = (ra, ca, *partner(
        lambda mb, nb: np.round(rng.uniform(-1, 1, (n, 1)) * (hm + mb - 1)[:, None]) * big_u
        + np.round(rng.uniform(-1, 1, (n, 1)) * (hn + nb - 1)[:, None]) * big_v))
    rb, cb, *_ = _lattice_rects(rng, n)
    rb[:, :2] = ra[:, :2] + rng.integers(-20, 20, (n, 2))
    cb += (rb[:, :2] - cb.mean(1))[:, None, :]
    pairs["lattice_mixed_directions"] = (ra, ca, rb, cb)
    same = ra.copy()
    same[:half, 4] += np.pi
    same[half:, 2], same[half:, 3] = ra[half:, 3], ra[half:, 2]
    same[half:, 4] -= np.pi / 2
    pairs["lattice_same_set"] = (ra, ca, same, ca.copy())
    # reorder to (a, b, corners a, corners b)
    return {k: (v[0], v[2], v[1], v[3]) for k, v in pairs.items()}


def make_rect_pairs(n: int = PAIRS_PER_KIND, seed: int = PAIR_SEED) -> RectPairs:
    """Rectangle pairs by kind, with the polygons the reference IoU is computed on."""
    rng = np.random.default_rng(seed)
    pairs: RectPairs = {k: (a, b, to_corners(a), to_corners(b)) for k, (a, b) in _float_pairs(rng, n).items()}
    pairs.update(_lattice_pairs(rng, n))
    return pairs


def shapely_iou(ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Reference IoU (N,) of convex quads given as corners (N, 4, 2), (N, 4, 2), with shapely (GEOS)."""
    import shapely  # the dev extra; imported here so that other areas' tests do not need it

    pa, pb = shapely.polygons(ca), shapely.polygons(cb)
    inter = shapely.area(shapely.intersection(pa, pb))
    return inter / (shapely.area(pa) + shapely.area(pb) - inter)


def _clip_area(subject: list, clipper: list) -> Fraction:
    """Exact area of convex ``subject`` clipped by convex ``clipper`` (Sutherland-Hodgman, rationals)."""

    def twice_area(poly: list) -> Fraction:
        return sum((poly[i][0] * poly[i - 1][1] - poly[i - 1][0] * poly[i][1] for i in range(len(poly))),
                   Fraction(0))

    orient = 1 if twice_area(clipper) < 0 else -1
    out = subject
    for i in range(len(clipper)):
        (ax, ay), (bx, by) = clipper[i], clipper[(i + 1) % len(clipper)]
        poly, out = out, []
        for j in range(len(poly)):
            p, q = poly[j], poly[(j + 1) % len(poly)]
            sp = orient * ((bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax))
            sq = orient * ((bx - ax) * (q[1] - ay) - (by - ay) * (q[0] - ax))
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
            if sq >= 0:
                out.append(q)
        if not out:
            return Fraction(0)
    return abs(twice_area(out)) / 2


def exact_iou_one(ca: np.ndarray, cb: np.ndarray) -> float:
    """IoU of two convex quads (4, 2), (4, 2) in exact rational arithmetic on their float corners."""
    pa = [tuple(Fraction(float(v)) for v in p) for p in ca]
    pb = [tuple(Fraction(float(v)) for v in p) for p in cb]
    inter = _clip_area(pa, pb)
    union = _clip_area(pa, pa) + _clip_area(pb, pb) - inter
    return float(inter / union) if union else 0.0


@pytest.fixture(scope="session")
def rect_pairs() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per kind: (a (N, 5), b (N, 5), corners a, corners b, shapely IoU (N,)); over 10,000 pairs in all."""
    return {k: (a, b, ca, cb, shapely_iou(ca, cb)) for k, (a, b, ca, cb) in make_rect_pairs().items()}


@pytest.fixture(scope="session")
def check_against_reference() -> Callable[..., dict[str, float]]:
    """Compare IoUs with shapely; where GEOS itself is off, the exact rational IoU decides.

    GEOS's overlay is not exact for nearly coincident edges (e.g. identical rectangles whose
    corners differ in the last bit can intersect in a MULTIPOINT), so a disagreement with
    shapely passes only if the exact IoU of the same corners agrees with the tested value
    and disagrees with shapely, and such cases stay rare.  Returns the max error per kind.
    """

    def check(pairs, iou_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], tol: float,
              max_geos_failures: float = 0.01) -> dict[str, float]:
        errors = {}
        for kind, (a, b, ca, cb, ref) in pairs.items():
            got = iou_fn(a, b)
            err = np.abs(got - ref)
            suspect = np.flatnonzero(~(err <= tol))
            assert len(suspect) <= max_geos_failures * len(a), (kind, len(suspect))
            for i in suspect:
                exact = exact_iou_one(ca[i], cb[i])
                assert abs(got[i] - exact) <= tol, (kind, i, a[i], b[i], got[i], exact, ref[i])
                assert abs(ref[i] - exact) > tol, (kind, i)
                err[i] = abs(got[i] - exact)
            errors[kind] = float(err.max())
        return errors

    return check


@pytest.fixture(scope="session")
def exact_iou() -> Callable[[np.ndarray, np.ndarray], float]:
    """IoU of two quads (4, 2), (4, 2) in exact rational arithmetic (slow: a few pairs only)."""
    return exact_iou_one
