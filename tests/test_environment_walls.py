"""Wall shapes: penetration, outward normal and closest point on hand-computed cases; outlines."""

import math

import numpy as np
import pytest

from passive_haptics.environment import (Circle, HalfPlane, Polyline, outline_normals, penetration,
                                         scene_from_dict, wall_outline)

S2 = math.sqrt(0.5)


def one(table):
    return scene_from_dict({"walls": [table]}).walls[0]


def approx_hit(hit, depth, normal, closest):
    assert hit is not None
    d, nx, ny, cx, cy = hit
    assert d == pytest.approx(depth, abs=1e-12)
    assert (nx, ny) == pytest.approx(normal, abs=1e-12)
    assert (cx, cy) == pytest.approx(closest, abs=1e-12)


def test_half_plane():
    w = one({"type": "half_plane", "point_m": [0.0, 0.25], "normal": [0.0, 2.0]})
    assert isinstance(w, HalfPlane) and w.normal == (0.0, 1.0)
    approx_hit(w.probe(0.1, 0.2), 0.05, (0.0, 1.0), (0.1, 0.25))
    assert w.probe(0.1, 0.3) is None and w.probe(0.1, 0.25) is None
    tilted = one({"type": "half_plane", "point_m": [0.0, 0.0], "normal": [1.0, 1.0]})
    approx_hit(tilted.probe(-0.1, 0.0), 0.1 * S2, (S2, S2), (-0.05, 0.05))


def test_segment_is_thin_with_a_solid_side_and_ends():
    # Direction +x; the outward normal on the left is +y, so the solid is below.
    w = one({"type": "segment", "points_m": [[0.0, 0.2], [0.4, 0.2]], "normal_side": "left", "max_depth_m": 0.03})
    assert isinstance(w, Polyline)
    approx_hit(w.probe(0.1, 0.19), 0.01, (0.0, 1.0), (0.1, 0.2))
    assert w.probe(0.1, 0.21) is None          # in front
    assert w.probe(0.1, 0.16) is None          # deeper than max_depth_m: the back of a thin wall
    assert w.probe(-0.01, 0.19) is None        # past the start
    assert w.probe(0.41, 0.19) is None         # past the end
    right = one({"type": "segment", "points_m": [[0.0, 0.2], [0.4, 0.2]], "normal_side": "right"})
    approx_hit(right.probe(0.1, 0.21), 0.01, (0.0, -1.0), (0.1, 0.2))
    assert right.probe(0.1, 0.19) is None
    assert right.max_depth_m == 0.05


def test_polyline_bends_either_way():
    # A roof /\ whose outward normals point down (right of travel): the solid is above it.
    roof = one({"type": "polyline", "points_m": [[0.0, 0.0], [0.1, 0.1], [0.2, 0.0]], "normal_side": "right",
                "max_depth_m": 1.0})
    assert roof.probe(0.1, 0.05) is None
    approx_hit(roof.probe(0.05, 0.07), 0.02 * S2, (S2, -S2), (0.06, 0.06))
    valley = one({"type": "polyline", "points_m": [[0.0, 0.1], [0.1, 0.0], [0.2, 0.1]], "normal_side": "left",
                  "max_depth_m": 1.0})
    # Valley \/ with the outward normals up: directly below the bottom vertex the normal points at the vertex.
    approx_hit(valley.probe(0.1, -0.02), 0.02, (0.0, 1.0), (0.1, 0.0))
    approx_hit(valley.probe(0.1 + 0.01, -0.01), math.hypot(0.01, 0.01), (-S2, S2), (0.1, 0.0))
    # Above an edge: out of contact; just below an edge: the edge normal.
    assert valley.probe(0.05, 0.06) is None
    approx_hit(valley.probe(0.05, 0.04), 0.01 * S2, (S2, S2), (0.055, 0.045))
    peak = one({"type": "polyline", "points_m": [[0.0, 0.0], [0.1, 0.1], [0.2, 0.0]], "normal_side": "left",
                "max_depth_m": 1.0})
    # Peak /\ with outward normals up: just outside the apex no contact, inside it the nearer edge.
    assert peak.probe(0.1, 0.11) is None
    approx_hit(peak.probe(0.1, 0.09), 0.01 * S2, (-S2, S2), (0.095, 0.095))


def square(ccw=True):
    pts = [[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.0, 0.2]]
    return one({"type": "polygon", "points_m": pts if ccw else pts[::-1]})


@pytest.mark.parametrize("ccw", [True, False])
def test_convex_polygon_either_orientation(ccw):
    w = square(ccw)
    approx_hit(w.probe(0.15, 0.19), 0.01, (0.0, 1.0), (0.15, 0.2))
    approx_hit(w.probe(0.03, 0.1), 0.03, (-1.0, 0.0), (0.0, 0.1))
    assert w.probe(0.25, 0.1) is None and w.probe(0.1, -0.01) is None


def test_non_convex_polygon():
    # An L: the square [0, 0.2]² minus its top-right quarter; the reflex corner is (0.1, 0.1).
    w = one({"type": "polygon", "points_m": [[0, 0], [0.2, 0], [0.2, 0.1], [0.1, 0.1], [0.1, 0.2], [0, 0.2]]})
    assert w.probe(0.15, 0.15) is None                     # in the notch
    approx_hit(w.probe(0.15, 0.09), 0.01, (0.0, 1.0), (0.15, 0.1))
    approx_hit(w.probe(0.09, 0.15), 0.01, (1.0, 0.0), (0.1, 0.15))
    # Diagonally inside the reflex corner the nearest surface point is the corner; the normal points at it.
    d = math.hypot(0.005, 0.01)
    approx_hit(w.probe(0.095, 0.09), d, (0.005 / d, 0.01 / d), (0.1, 0.1))


def test_circle_disc_and_enclosure():
    disc = one({"type": "circle", "center_m": [0.3, 0.3], "radius_m": 0.05})
    assert isinstance(disc, Circle)
    approx_hit(disc.probe(0.3, 0.34), 0.01, (0.0, 1.0), (0.3, 0.35))
    assert disc.probe(0.3, 0.36) is None
    assert disc.probe(0.3, 0.3)[0] == pytest.approx(0.05)
    ring = one({"type": "circle", "center_m": [0.0, 0.0], "radius_m": 0.5, "inside": True})
    approx_hit(ring.probe(0.0, 0.52), 0.02, (0.0, -1.0), (0.0, 0.5))
    assert ring.probe(0.0, 0.4) is None


def test_vectorised_penetration_keeps_the_shape():
    w = square()
    pts = np.array([[[0.15, 0.19], [0.3, 0.3]], [[0.1, 0.1], [0.03, 0.1]]])
    np.testing.assert_allclose(penetration(w, pts), [[0.01, 0.0], [0.1, 0.03]], atol=1e-12)
    with pytest.raises(ValueError, match="points"):
        penetration(w, [1.0, 2.0, 3.0])


def test_outlines_for_plots():
    floor = one({"type": "half_plane", "point_m": [0.0, 0.25], "normal": [0.0, 1.0]})
    np.testing.assert_allclose(wall_outline(floor, (-0.5, 0.5, 0.0, 1.0)), [[0.5, 0.25], [-0.5, 0.25]])
    assert wall_outline(floor, (-0.5, 0.5, 0.3, 1.0)).shape == (0, 2)
    diag = one({"type": "half_plane", "point_m": [0.0, 0.0], "normal": [1.0, 1.0]})
    line = wall_outline(diag, (-1, 1, -1, 1))
    np.testing.assert_allclose(sorted(map(tuple, line)), [(-1.0, 1.0), (1.0, -1.0)], atol=1e-12)
    sq = wall_outline(square(), (0, 1, 0, 1))
    assert sq.shape == (5, 2) and np.all(sq[0] == sq[-1])
    circle = wall_outline(one({"type": "circle", "center_m": [0.1, 0.0], "radius_m": 0.2}))
    np.testing.assert_allclose(np.hypot(circle[:, 0] - 0.1, circle[:, 1]), 0.2)
    mid, normals = outline_normals(square())
    np.testing.assert_allclose(normals, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-12)
    mid, normals = outline_normals(floor, (-0.5, 0.5, 0.0, 1.0))
    np.testing.assert_allclose(normals, [[0.0, 1.0]])
