"""contact(): the desired force F_Cd = k Δx n_s (Eq. 1 generalised), one-sided damping, corners, scene tables."""

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from passive_haptics.environment import SceneError, contact, scene_from_dict, scene_from_toml_file

FLOOR = {"id": "floor", "type": "half_plane", "point_m": [0.0, 0.25], "normal": [0.0, 1.0],
         "stiffness_N_m": 2000.0, "damping_N_s_m": 10.0}
SIDE = {"id": "side", "type": "half_plane", "point_m": [0.3, 0.0], "normal": [-1.0, 0.0], "stiffness_N_m": 1000.0}


def test_spring_force_and_no_force_outside():
    scene = scene_from_dict({"walls": [FLOOR]})
    c = contact(scene, (0.1, 0.24))
    assert c.in_contact and c.wall_id == "floor"
    assert c.penetration_m == pytest.approx(0.01)
    assert c.force_N == pytest.approx((0.0, 20.0))
    assert c.normal == (0.0, 1.0) and c.closest_point_m == pytest.approx((0.1, 0.25))
    out = contact(scene, (0.1, 0.26), (0.0, -1.0))
    assert out == (False, "", 0.0, (0.0, 0.0), (0.1, 0.26), (0.0, 0.0), ())


def test_damping_resists_entry_and_never_pulls_in():
    scene = scene_from_dict({"walls": [FLOOR]})
    assert contact(scene, (0.1, 0.24), (0.5, -0.2)).force_N == pytest.approx((0.0, 20.0 + 10.0 * 0.2))
    assert contact(scene, (0.1, 0.24), (0.5, +0.2)).force_N == pytest.approx((0.0, 20.0))  # moving out: spring only
    assert contact(scene, (0.1, 0.2499999), (0.0, 5.0)).force_N[1] >= 0.0


def test_corner_sums_the_walls_and_reports_the_strongest():
    scene = scene_from_dict({"walls": [FLOOR, SIDE]})
    c = contact(scene, (0.31, 0.23))
    assert c.force_N == pytest.approx((-10.0, 40.0))
    assert c.wall_id == "floor" and c.normal == (0.0, 1.0) and c.penetration_m == pytest.approx(0.02)
    assert [h.wall_id for h in c.hits] == ["floor", "side"]
    assert c.hits[1].force_N == pytest.approx((-10.0, 0.0))
    deep_side = contact(scene, (0.35, 0.245))
    assert deep_side.wall_id == "side" and deep_side.force_N == pytest.approx((-50.0, 10.0))
    for hit in (c, deep_side):
        assert hit.force_N[0] * hit.normal[0] + hit.force_N[1] * hit.normal[1] >= 0


def test_scene_defaults_and_ids():
    scene = scene_from_dict({"stiffness_N_m": 500.0, "damping_N_s_m": 2.0, "max_depth_m": 0.01, "walls": [
        {"type": "segment", "points_m": [[0, 0], [1, 0]]},
        {"type": "circle", "center_m": [0, 0], "radius_m": 0.1, "stiffness_N_m": 800.0}]})
    seg, disc = scene.walls
    assert (seg.id, seg.stiffness_N_m, seg.damping_N_s_m, seg.max_depth_m) == ("wall0", 500.0, 2.0, 0.01)
    assert (disc.id, disc.stiffness_N_m, disc.max_depth_m) == ("wall1", 800.0, math.inf)
    assert scene.wall("wall1") is disc
    with pytest.raises(KeyError):
        scene.wall("nope")


def test_scene_from_toml_file(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text('stiffness_N_m = 1500.0\n[[walls]]\nid = "floor"\ntype = "half_plane"\n'
                    'point_m = [0.0, 0.25]\nnormal = [0.0, 1.0]\n')
    scene = scene_from_toml_file(path)
    assert scene.walls[0].id == "floor" and scene.walls[0].stiffness_N_m == 1500.0
    path.write_text('[[walls]]\ntype = "circle"\ncenter_m = [0, 0]\nradius_m = -1\n')
    with pytest.raises(SceneError, match=r"scene.toml: walls\[0\].radius_m: expected a number > 0"):
        scene_from_toml_file(path)
    path.write_text("walls = [")
    with pytest.raises(SceneError, match="not valid TOML"):
        scene_from_toml_file(path)


GOOD_CIRCLE = {"type": "circle", "center_m": [0, 0], "radius_m": 0.1}


@pytest.mark.parametrize("table, key, text", [
    ({"walls": [FLOOR, {"type": "circle", "center_m": [0, 0], "radius_m": -1}]}, "walls[1].radius_m",
     "expected a number > 0"),
    ({"walls": [{"type": "wedge"}]}, "walls[0].type", "half_plane"),
    ({"walls": [{"center_m": [0, 0]}]}, "walls[0].type", "expected one of"),
    ({"walls": [{**GOOD_CIRCLE, "radius": 1}]}, "walls[0].radius", "unknown key"),
    ({"walls": [{"type": "circle", "center_m": [0, 0]}]}, "walls[0].radius_m", "missing"),
    ({"walls": [{**GOOD_CIRCLE, "center_m": [0]}]}, "walls[0].center_m", "two numbers"),
    ({"walls": [{**GOOD_CIRCLE, "inside": "yes"}]}, "walls[0].inside", "true or false"),
    ({"walls": [{**GOOD_CIRCLE, "stiffness_N_m": 0}]}, "walls[0].stiffness_N_m", "> 0"),
    ({"walls": [{**GOOD_CIRCLE, "damping_N_s_m": -1}]}, "walls[0].damping_N_s_m", "≥ 0"),
    ({"walls": [{**GOOD_CIRCLE, "id": ""}]}, "walls[0].id", "non-empty"),
    ({"walls": [{**GOOD_CIRCLE, "id": "a"}, {**GOOD_CIRCLE, "id": "a"}]}, "walls[1].id", "duplicate"),
    ({"walls": [{**FLOOR, "normal": [0, 0]}]}, "walls[0].normal", "non-zero"),
    ({"walls": [{**FLOOR, "point_m": [0, math.nan]}]}, "walls[0].point_m[1]", "finite"),
    ({"walls": [{"type": "segment", "points_m": [[0, 0], [1, 0], [2, 0]]}]}, "walls[0].points_m", "exactly 2"),
    ({"walls": [{"type": "segment", "points_m": [[0, 0], [0, 0]]}]}, "walls[0].points_m[1]", "repeats"),
    ({"walls": [{"type": "polyline", "points_m": [[0, 0], [1, 0]], "normal_side": "up"}]},
     "walls[0].normal_side", "'left' or 'right'"),
    ({"walls": [{"type": "polyline", "points_m": [[0, 0], [1, 0]], "max_depth_m": 0}]}, "walls[0].max_depth_m", "> 0"),
    ({"walls": [{"type": "polygon", "points_m": [[0, 0], [1, 1]]}]}, "walls[0].points_m", "at least 3"),
    ({"walls": [{"type": "polygon", "points_m": [[0, 0], [1, 1], [1, 0], [0, 1]]}]}, "walls[0].points_m", "cross"),
    ({"walls": [{"type": "polygon", "points_m": [[0, 0], [1, 1], [2, 2]]}]}, "walls[0].points_m", "no area"),
    ({"walls": [{"type": "polyline", "points_m": [[-0.5, 0], [0.5, 0], [0, 0.5], [0, -0.5]]}]}, "walls[0].points_m",
     "segments 0 and 2 cross"),  # the case hypothesis found: no consistent inside
    ({"walls": [{"type": "polyline", "points_m": [[0, 0], [1, 0], [0.5, 0]]}]}, "walls[0].points_m", "fold back"),
    ({"walls": [{"type": "polyline", "points_m": [[0.0625, 1e-9], [0, 0], [0.5, 0]]}]}, "walls[0].points_m", "fold back"),
    ({"walls": [{"type": "polygon", "points_m": [[0, 0], [1, 0], [0.5, 1e-9]]}]}, "walls[0].points_m", "fold back"),
    ({"walls": [{"type": "polygon", "points_m": [[0, 0], [1, 0], [1, 1], [0, 0]]}]}, "walls[0].points_m[3]",
     "repeats"),
    ({"walls": [1]}, "walls[0]", "table"),
    ({"walls": {"a": 1}}, "walls", "list"),
    ({"wals": []}, "wals", "unknown scene key"),
    ([], "scene", "table"),
])
def test_bad_scenes_name_the_key(table, key, text):
    with pytest.raises(SceneError, match=text) as err:
        scene_from_dict(table)
    assert err.value.key == key
    assert str(err.value).startswith(f"{key}: ")
    assert isinstance(err.value, ValueError)


def test_a_prefix_names_nested_scenes():
    with pytest.raises(SceneError) as err:
        scene_from_dict({"walls": [{"type": "circle", "center_m": [0, 0], "radius_m": -1}]}, key="wall.scene.")
    assert err.value.key == "wall.scene.walls[0].radius_m"


# --------------------------------------------------------------------------- property tests
coord = st.floats(-0.5, 0.5)
point = st.tuples(coord, coord)
unit = st.floats(0.0, 2 * math.pi).map(lambda a: [math.cos(a), math.sin(a)])


def wall_tables():
    common = {"stiffness_N_m": st.floats(10.0, 5000.0), "damping_N_s_m": st.floats(0.0, 50.0)}
    half = st.fixed_dictionaries({"type": st.just("half_plane"), "point_m": point, "normal": unit, **common})
    circle = st.fixed_dictionaries({"type": st.just("circle"), "center_m": point, "radius_m": st.floats(0.01, 0.3),
                                    "inside": st.booleans(), **common})
    line = st.fixed_dictionaries({"type": st.just("polyline"), "normal_side": st.sampled_from(["left", "right"]),
                                  "points_m": st.lists(point, min_size=2, max_size=5, unique=True),
                                  "max_depth_m": st.floats(0.01, 0.2), **common})
    # Star-shaped polygons (sorted angles about a centre) are simple, convex or not. Angles are whole
    # degrees: two as close as 0 and 2π (or 1e-180) would make a sliver of zero width, not a polygon.
    poly = st.builds(lambda c, radii, degrees, extra: {"type": "polygon", **extra, "points_m": [
        [c[0] + r * math.cos(math.radians(a)), c[1] + r * math.sin(math.radians(a))] for r, a in zip(radii, sorted(degrees))]},
        point, st.lists(st.floats(0.05, 0.3), min_size=8, max_size=8),
        st.lists(st.integers(0, 359), min_size=3, max_size=8, unique=True),
        st.fixed_dictionaries(common))
    return st.one_of(half, circle, line, poly)


def build(tables):
    try:
        return scene_from_dict({"walls": tables})
    except SceneError:
        return None  # e.g. a random polyline with a repeated point; not what these tests are about


@given(st.lists(wall_tables(), min_size=1, max_size=2), point, point)
@settings(max_examples=400, deadline=None)
def test_force_is_never_attractive_and_zero_out_of_contact(tables, x, v):
    scene = build(tables)
    if scene is None:
        return
    c = contact(scene, x, v)
    fn = c.force_N[0] * c.normal[0] + c.force_N[1] * c.normal[1]
    if not c.in_contact:
        assert c.force_N == (0.0, 0.0) and c.penetration_m == 0.0 and c.hits == ()
        return
    assert fn >= -1e-9 * math.hypot(*c.force_N)
    assert c.penetration_m > 0
    for h, wall in zip(c.hits, [w for w in scene.walls if w.id in {h.wall_id for h in c.hits}]):
        assert h.force_N[0] * h.normal[0] + h.force_N[1] * h.normal[1] >= h.penetration_m * wall.stiffness_N_m * (1 - 1e-12)
        assert math.hypot(*h.normal) == pytest.approx(1.0)
        # The closest surface point is Δx along the outward normal from the endpoint.
        assert h.closest_point_m == pytest.approx((x[0] + h.penetration_m * h.normal[0],
                                                   x[1] + h.penetration_m * h.normal[1]), abs=1e-9)
        assert h.penetration_m <= wall.max_depth_m


def reflex_corners(pts) -> tuple:
    """The corners of a simple polygon whose interior angle exceeds 180°."""
    n = len(pts)
    area2 = sum(ax * by - bx * ay for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1]))
    out = []
    for i in range(n):
        (ax, ay), (bx, by), (qx, qy) = pts[i - 1], pts[i], pts[(i + 1) % n]
        turn = (bx - ax) * (qy - by) - (by - ay) * (qx - bx)
        if turn * area2 < 0:  # turning against the polygon's orientation
            out.append(pts[i])
    return tuple(out)


@given(wall_tables(), point)
@settings(max_examples=200, deadline=None)
def test_closest_point_is_out_of_contact_and_penetration_agrees(table, x):
    scene = build([table])
    if scene is None:
        return
    from passive_haptics.environment import penetration
    wall = scene.walls[0]
    c = contact(scene, x)
    assert float(penetration(wall, [x])[0]) == c.penetration_m
    if c.in_contact:
        cx, cy = c.closest_point_m
        # A thin wall's inner vertex is the documented exception: there the slabs of the two
        # segments overlap, and a step out of one face can land in the other's slab.
        inner = getattr(wall, "points_m", ())[1:-1] if table["type"] == "polyline" else ()
        # So is a polygon's reflex corner (a notch into the solid): the way out from a point below it,
        # through the corner, can run on into the solid on the notch's far side.
        inner = tuple(inner) + (reflex_corners(wall.points_m) if table["type"] == "polygon" else ())
        assume(not any(math.hypot(cx - px, cy - py) < 1e-9 for px, py in inner))
        # Just outside the surface point along the normal there is no contact.
        assert wall.probe(cx + 1e-7 * c.normal[0], cy + 1e-7 * c.normal[1]) is None
