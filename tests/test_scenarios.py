"""Scenarios and their layouts, checked independently of the generator: the
clearances on the very obstacles the simulator receives (shapely, and
python-fcl on extruded footprints), the path on a grid of our own."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from fgrl import msgs
from fgrl.scenarios import LayoutGenerator, ScenarioError, builtin_names, load_scenario, resolve, shapes
from fgrl.scenarios.cli import main as scenario_cli
from fgrl.world import Circle
from scipy import ndimage

ENVS = ["env1", "env2", "env3", "env4", "env5", "env6"]
LAYOUTS_PER_ENV = 200


def sim_geometry(placed) -> shapely.Geometry:
    """One placed obstacle as the simulator gets it."""
    parts = []
    for o in placed.sim_obstacles():
        if isinstance(o, Circle):
            parts.append(shapely.Point(o.center).buffer(o.radius, quad_segs=64))
        else:
            parts.append(shapely.Polygon(o.vertices))
    return shapely.union_all(parts)


def grid_path_exists(layout, clearance, res=0.05, tolerance=0.06) -> bool:
    """Breadth-first (connected components) on cell centres that keep clearance - tolerance."""
    a = layout.arena
    xs = np.arange(a.min_x + res / 2, a.max_x, res)
    ys = np.arange(a.min_y + res / 2, a.max_y, res)
    gx, gy = np.meshgrid(xs, ys)
    scene = shapely.union_all([sim_geometry(o) for o in layout.obstacles])
    need = clearance - tolerance
    free = (gx >= a.min_x + need) & (gx <= a.max_x - need) & (gy >= a.min_y + need) & (gy <= a.max_y - need)
    if not scene.is_empty:
        # Exact distance to the obstacles, on the cells near them only.
        near = shapely.intersects_xy(scene.buffer(need + res), gx, gy)
        d = np.full(gx.shape, np.inf)
        d[near] = shapely.distance(scene, shapely.points(gx[near], gy[near]))
        free &= d >= need
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))

    def cell(p):
        return int((p[1] - a.min_y) / res), int((p[0] - a.min_x) / res)

    s, g = labels[cell(layout.start[:2])], labels[cell(layout.goal)]
    return bool(s and s == g)


@pytest.fixture(scope="module", params=ENVS)
def env_layouts(request):
    scenario = resolve(request.param)
    gen = LayoutGenerator(scenario, seed=12345)
    return scenario, [gen.layout(i) for i in range(LAYOUTS_PER_ENV)]


def test_six_scenarios_are_shipped():
    assert builtin_names() == ENVS
    for name in ENVS:
        assert resolve(name).familiar == (name in ENVS[:4])


def test_layouts_are_deterministic_and_new_every_episode():
    s = resolve("env3")
    a, b = LayoutGenerator(s, seed=4), LayoutGenerator(s, seed=4)
    first = [next(a) for _ in range(3)]
    again = [next(b) for _ in range(3)]
    for x, y in zip(first, again, strict=True):
        assert x.start == y.start and x.goal == y.goal and x.sim_seed == y.sim_seed
        assert [(o.x, o.y, o.yaw) for o in x.obstacles] == [(o.x, o.y, o.yaw) for o in y.obstacles]
    assert first[0].obstacles[0].x != first[1].obstacles[0].x  # a new layout per episode
    other = LayoutGenerator(s, seed=5).layout(0)
    assert other.obstacles[0].x != first[0].obstacles[0].x
    # Random access: layout 2 is the same whether or not 0 and 1 were drawn.
    assert LayoutGenerator(s, seed=4).layout(2).obstacles[0].x == first[2].obstacles[0].x
    # Different scenarios of one seed do not share their stream.
    assert LayoutGenerator(resolve("env2"), seed=4).layout(0).start[2] != first[0].start[2]


def test_every_layout_keeps_its_clearances_and_has_a_path(env_layouts):
    scenario, layouts = env_layouts
    p = scenario.placement
    goals = [shapely.Point(g) for g in scenario.goal_points]
    start = shapely.Point(scenario.start)
    arena = shapely.box(0, 0, scenario.arena.width, scenario.arena.height)
    counts = set()
    for layout in layouts:
        geoms = [sim_geometry(o) for o in layout.obstacles]
        counts.add(len(geoms))
        assert layout.goal in scenario.goal_points
        for g in geoms:
            assert arena.contains(g)
            assert g.distance(start) >= p.start_clearance - 1e-9
            assert min(g.distance(q) for q in goals) >= p.goal_clearance - 1e-9
        for i in range(len(geoms)):
            for j in range(i):
                assert geoms[i].distance(geoms[j]) >= p.obstacle_clearance - 1e-9
        assert grid_path_exists(layout, scenario.path_clearance), f"layout {layout.index}: no path"
    lo = sum(g.count[0] for g in scenario.obstacles)
    hi = sum(g.count[1] for g in scenario.obstacles)
    assert counts <= set(range(lo, hi + 1))


def test_clearances_hold_for_python_fcl_too(env_layouts):
    scenario, layouts = env_layouts
    for layout in layouts[:8]:
        manager = trimesh.collision.CollisionManager()
        for k, o in enumerate(layout.obstacles):
            for m, sim in enumerate(o.sim_obstacles()):
                if isinstance(sim, Circle):
                    mesh = trimesh.creation.cylinder(radius=sim.radius, height=1.0, sections=64)
                    mesh.apply_translation((*sim.center, 0.5))
                else:
                    mesh = trimesh.creation.extrude_polygon(shapely.Polygon(sim.vertices), 1.0)
                manager.add_object(f"{k}:{m}", mesh)
        _, pairs = manager.in_collision_internal(return_names=True)
        clashes = {tuple(sorted(int(n.split(":")[0]) for n in pair)) for pair in pairs}
        assert all(a == b for a, b in clashes), f"obstacles overlap: {clashes}"
        disc = trimesh.creation.cylinder(radius=1e-3, height=1.0)
        disc.apply_translation((*scenario.start, 0.5))
        assert manager.min_distance_single(disc) >= scenario.placement.start_clearance - 2e-3


def test_the_simulator_accepts_every_generated_layout(sim, lcm_bus):
    from fgrl.simclient import SimClient

    with SimClient("r0", lcm_url=lcm_bus, timeout_s=1.0) as c:
        episode = 0
        for name in ENVS:
            gen = LayoutGenerator(resolve(name), seed=7)
            for i in range(25):
                episode += 1
                layout = gen.layout(i)
                obs = c.reset(layout.reset(robot="r0", episode_id=episode))
                assert (obs.x, obs.y) == pytest.approx(layout.start[:2], abs=1e-5)
                assert min(obs.ranges) > scenario_min_range(name)


def scenario_min_range(name: str) -> float:
    """The start clearance minus the LiDAR's float rounding: nothing may be nearer."""
    return resolve(name).placement.start_clearance - 1e-3


def test_reset_message_carries_the_layout():
    layout = LayoutGenerator(resolve("env6"), seed=1).layout(3)
    m = msgs.episode_reset_t.decode(layout.reset(robot="r7", episode_id=99).encode())
    assert m.episode_id == 99 and m.seed == layout.sim_seed
    assert (m.robots[0].robot, m.robots[0].x, m.robots[0].y) == ("r7", *layout.start[:2])
    assert (m.robots[0].goal_x, m.robots[0].goal_y) == layout.goal
    assert m.num_obstacles == sum(len(o.sim_obstacles()) for o in layout.obstacles)
    assert (m.arena_max_x, m.arena_max_y) == (10.0, 10.0)


def test_a_shelf_is_its_legs_at_lidar_height():
    fp = shapes.builtin_footprint("shelf", 0.17)
    assert len(fp.pieces) == 4
    for piece in fp.pieces:
        poly = shapely.Polygon(piece)
        assert poly.area == pytest.approx(0.05 * 0.05, rel=1e-6)
    centres = sorted((round(float(p[:, 0].mean()), 3), round(float(p[:, 1].mean()), 3)) for p in fp.pieces)
    assert centres == [(-0.475, -0.175), (-0.475, 0.175), (0.475, -0.175), (0.475, 0.175)]
    # At the height of a board the section is the board.
    board = shapes.builtin_footprint("shelf", 0.36)
    assert shapely.union_all([shapely.Polygon(p) for p in board.pieces]).area == pytest.approx(0.4, rel=1e-3)
    # The shipped mesh file has the same legs.
    data = Path(shapes.__file__).parent / "data" / "meshes" / "shelf.obj"
    assert len(shapes.file_footprint(str(data), 0.17, data.stat().st_mtime).pieces) == 4


@pytest.mark.parametrize("name", ["box", "l_wall", "star", "shelf", "pallet_stack"])
def test_scaled_section_is_the_section_of_the_scaled_mesh(name):
    mesh = shapes.builtin_mesh(name)
    fp = shapes.footprint_of(mesh, 0.17)
    scaled = mesh.copy()
    scaled.apply_scale((1.7, 0.6, 1.0))
    direct = shapely.union_all([shapely.Polygon(p) for p in shapes.footprint_of(scaled, 0.17).pieces])
    ours = shapely.union_all([shapely.Polygon(p * (1.7, 0.6)) for p in fp.pieces])
    assert direct.symmetric_difference(ours).area < 1e-9


def test_unfamiliar_environments_use_no_familiar_shape():
    familiar_kinds = set().union(*(resolve(n).kinds for n in ENVS[:4]))
    familiar_sources = {g.source for n in ENVS[:4] for g in resolve(n).obstacles}
    for name in ("env5", "env6"):
        s = resolve(name)
        assert not (s.kinds & familiar_kinds), name
        assert not ({g.source for g in s.obstacles} & familiar_sources), name


def test_concave_footprints_go_as_loops_convex_as_polygons():
    from fgrl.world import ClosedLoop, ConvexPolygon

    for layout in (
        LayoutGenerator(resolve("env4"), seed=2).layout(0),
        LayoutGenerator(resolve("env5"), seed=2).layout(0),
    ):
        for o in layout.obstacles:
            for sim in o.sim_obstacles():
                poly = shapely.Polygon(sim.vertices)
                convex = math.isclose(poly.area, poly.convex_hull.area, rel_tol=1e-9)
                if isinstance(sim, ConvexPolygon):
                    assert convex and len(sim.vertices) <= 8
                else:
                    assert isinstance(sim, ClosedLoop) and (not convex or len(sim.vertices) > 8)


# -- bad input ------------------------------------------------------------------------------


def write(tmp_path, text, name="mine.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = """
name = "mine"
[[obstacles]]
shape = "box"
count = 3
size = [0.3, 0.5]
"""


@pytest.mark.parametrize(
    "text, field, problem",
    [
        ("colour = 'red'\n" + GOOD, ": colour:", "unknown key"),
        (
            GOOD.replace("size = [0.3, 0.5]", "size = [0.3, 0.5]\nsides = 5"),
            "obstacles[0].sides",
            "unknown key",
        ),
        (GOOD.replace("count = 3", "count = 'three'"), "obstacles[0].count", "integer"),
        (GOOD.replace("[0.3, 0.5]", "[-0.3, 0.5]"), "obstacles[0].size", "positive"),
        (GOOD.replace("[0.3, 0.5]", "[0.5, 0.3]"), "obstacles[0].size", "min <= max"),
        (GOOD.replace('shape = "box"', 'shape = "blob"'), "obstacles[0].shape", "unknown shape"),
        (GOOD.replace('shape = "box"', 'shape = "box"\nmesh = "x.obj"'), "obstacles[0]", "exactly one"),
        (GOOD + "[arena]\nwidth = 'wide'\n", "arena.width", "finite number"),
        (GOOD + "[robot]\nradius = -1\n", "robot.radius", "> 0.0"),
        (GOOD + "[goals]\ncorner_margin = 0.3\n", "goals.corner_margin", "closer than"),
        (GOOD + "[placement]\nmax_draws = 0\n", "placement.max_draws", ">= 1"),
        ("name = 3\n", "name", "non-empty string"),
        (GOOD + "[robot]\nlidar_height = 5.0\n", "obstacles[0]", "no cross-section"),
        ("name = 'x'\n[[obstacles]\n", "", "not valid TOML"),
    ],
)
def test_bad_scenario_files_name_the_file_and_the_field(tmp_path, text, field, problem):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    message = str(err.value)
    assert str(path) in message and field in message and problem in message, message


def test_a_mesh_that_does_not_load_is_named(tmp_path):
    (tmp_path / "broken.obj").write_text("this is not a mesh\n")
    path = write(tmp_path, GOOD.replace('shape = "box"', 'mesh = "broken.obj"'))
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.mesh"):
        load_scenario(path)
    path = write(tmp_path, GOOD.replace('shape = "box"', 'mesh = "missing.obj"'))
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(path)


def test_a_users_mesh_file_is_loaded(tmp_path):
    shapes.builtin_mesh("star").export(tmp_path / "widget.stl")
    s = load_scenario(write(tmp_path, GOOD.replace('shape = "box"', 'mesh = "widget.stl"')))
    assert s.kinds == {"widget"}
    assert len(LayoutGenerator(s, seed=0).layout(0).obstacles) == 3


def test_a_clearance_that_cannot_be_met_fails_with_the_rule(tmp_path):
    path = write(
        tmp_path,
        GOOD.replace("count = 3", "count = 40") + "[placement]\nobstacle_clearance = 3.0\nmax_draws = 3\n",
    )
    s = load_scenario(path)
    with pytest.raises(ScenarioError) as err:
        LayoutGenerator(s, seed=0).layout(0)
    assert str(path) in str(err.value) and "obstacle_clearance 3.0 m" in str(err.value)
    path = write(tmp_path, GOOD + "[placement]\ngoal_clearance = 8.0\nmax_draws = 3\n", name="far.toml")
    with pytest.raises(ScenarioError) as err:
        LayoutGenerator(load_scenario(path), seed=0).layout(0)
    assert str(path) in str(err.value) and "goal_clearance 8.0 m" in str(err.value)


def test_cli_check_list_render(tmp_path, capsys):
    assert scenario_cli(["list"]) == 0
    listing = capsys.readouterr().out
    assert all(n in listing for n in ENVS)
    out = tmp_path / "env6.png"
    assert scenario_cli(["render", "env6", "--seed", "3", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert scenario_cli(["check", str(write(tmp_path, GOOD)), "--layouts", "3"]) == 0
    bad = write(tmp_path, GOOD + "colour = 1\n", name="bad.toml")
    assert scenario_cli(["check", str(bad)]) == 2
    assert "bad.toml: obstacles[0].colour: unknown key" in capsys.readouterr().err
