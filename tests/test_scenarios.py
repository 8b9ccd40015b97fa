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
from scipy import ndimage

from fgrl.scenarios import LayoutGenerator, ScenarioError, builtin_names, load_scenario, resolve, scenario_sets, shapes
from fgrl.scenarios.cli import main as scenario_cli
from fgrl.sim.world import Circle
from fgrl.transport import msgs

CONVEX = ["env1", "env2", "env3", "env4", "env5", "env6"]
CONCAVE = ["env1", "env2", "env3", "concave-walls", "concave-crosses", "concave-bays"]
ENVS = sorted(set(CONVEX + CONCAVE))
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
        assert resolve(name).familiar == (name in CONVEX[:4] + CONCAVE[:4])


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
    from fgrl.sim.client import SimClient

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


@pytest.mark.parametrize("group", ["convex", "concave"])
def test_unfamiliar_environments_use_no_familiar_shape(group):
    chosen = scenario_sets()[group]
    assert len(chosen.familiar) == 4 and len(chosen.unfamiliar) == 2
    familiar_kinds = set().union(*(resolve(n).kinds for n in chosen.familiar))
    familiar_sources = {g.source for n in chosen.familiar for g in resolve(n).obstacles}
    for name in chosen.unfamiliar:
        s = resolve(name)
        assert not (s.kinds & familiar_kinds), name
        assert not ({g.source for g in s.obstacles} & familiar_sources), name


def _concave_pieces(name: str) -> list[str]:
    """The kinds of a scenario whose section at the LiDAR's height has a piece with a concave outline."""
    return [g.kind for g in resolve(name).obstacles for p in g.footprint.pieces
            if shapely.Polygon(p).convex_hull.area - shapely.Polygon(p).area > 1e-6]  # fmt: skip


def test_the_paper_set_is_convex_and_the_concave_set_is_not():
    assert scenario_sets()["convex"].scenarios == tuple(CONVEX)
    assert scenario_sets()["concave"].scenarios == tuple(CONCAVE)
    for name in CONVEX:
        assert _concave_pieces(name) == [], name
    for name in CONCAVE[3:]:
        assert _concave_pieces(name), name
    assert set(_concave_pieces("concave-bays")) == {"bay", "dead_end"}  # the doorway's slabs are convex


def test_a_list_of_scenarios_takes_sets_names_and_files(tmp_path):
    from fgrl.scenarios import expand

    assert expand("convex", trained=True) == ["env1", "env2", "env3", "env4"]
    assert expand("convex", trained=False) == CONVEX
    assert expand("concave", trained=True) == CONCAVE[:4]
    mine = tmp_path / "mine.toml"
    mine.write_text(GOOD)
    assert expand(f" env5, concave ,{mine}", trained=True) == ["env5", *CONCAVE[:4], str(mine)]
    for bad, said in (("env9", "neither a shipped scenario"), (" , ", "names no scenario"), ("convex,nope", "nope")):
        with pytest.raises(ScenarioError, match=said):
            expand(bad, trained=False)


def test_concave_footprints_go_as_loops_convex_as_polygons():
    from fgrl.sim.world import ClosedLoop, ConvexPolygon

    for layout in (
        LayoutGenerator(resolve("concave-walls"), seed=2).layout(0),
        LayoutGenerator(resolve("concave-crosses"), seed=2).layout(0),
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


# -- detours (fgrl.scenarios.detour, fgrl-scenario detours) -----------------------------


def detour_layout(goal, obstacles=()):
    from fgrl.scenarios.generator import Layout, PlacedObstacle
    from fgrl.sim.world import Arena

    placed = []
    for cx, cy, r in obstacles:  # discs, as the generator places cylinders
        t = np.linspace(0.0, 2 * math.pi, 256, endpoint=False)
        ring = np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1)
        placed.append(PlacedObstacle("cylinder", cx, cy, 0.0, 2 * r, 2 * r, (ring,), (cx, cy, r)))
    return Layout("t", 0, 0, 0, (5.0, 5.0, 0.0), goal, tuple(placed), Arena(), 1)


@pytest.mark.parametrize("goal", [(9.0, 5.0), (8.5, 8.5), (9.0, 6.0), (8.0, 6.5), (6.0, 9.0)])
def test_a_free_straight_line_is_no_detour_in_any_direction(goal):
    from fgrl.scenarios.detour import detour_ratio

    assert 1.0 <= detour_ratio(detour_layout(goal), 0.7) <= 1.03  # the grid's worst direction, 13 degrees: +2.75%


def test_the_way_round_a_disc_is_its_tangents_and_arc():
    from fgrl.scenarios.detour import shortest_path_length

    # Start and goal 3 m either side of a disc of radius 0.5 on the line between them: the
    # shortest way keeping c = 0.7 runs along the tangents to the grown disc (R = 1.2) and
    # its arc between them.
    d, R = 3.0, 0.5 + 0.7
    tangent, arc = math.sqrt(d * d - R * R), R * (math.pi - 2 * math.acos(R / d))
    layout = replace_start(detour_layout((8.0, 5.0), [(5.0, 5.0, 0.5)]), (2.0, 5.0))
    assert shortest_path_length(layout, 0.7) == pytest.approx(2 * tangent + arc, rel=0.03)
    assert shortest_path_length(layout, 0.7) > 6.0 * 1.03  # and it is a detour


def replace_start(layout, xy):
    from dataclasses import replace

    return replace(layout, start=(*xy, 0.0))


def test_no_way_at_the_clearance_is_an_infinite_detour():
    from fgrl.scenarios.detour import detour_bin, detour_ratio

    # Discs 1 m apart in a ring round the start: a gap of 1 m minus their width, too narrow for c = 0.7.
    ring = [
        (5 + 1.6 * math.cos(a), 5 + 1.6 * math.sin(a), 0.3) for a in np.linspace(0, 2 * math.pi, 10, endpoint=False)
    ]
    layout = detour_layout((8.5, 8.5), ring)
    assert detour_ratio(layout, 0.7) == math.inf and detour_bin(math.inf) == 4
    assert detour_ratio(layout, 0.1) < 1.1  # a thinner robot passes between them (gaps of 0.4 m)


def test_every_generated_layout_has_a_finite_detour_at_its_clearance():
    from fgrl.scenarios.detour import detour_ratio

    for name in ("env4", "env6", "concave-bays"):
        s = resolve(name)
        gen = LayoutGenerator(s, seed=3)
        # The grid differs from the generator's exact check by its 3% and half a cell.
        assert all(1.0 <= detour_ratio(gen.layout(i), s.path_clearance - 0.05) < math.inf for i in range(4))


def test_detours_cli_tables_layouts_and_models_and_refuses_what_does_not_fit(tmp_path, capsys):
    import json

    from fgrl.scenarios.detour import detour_bin, detour_ratio

    s = resolve("env4")
    gen = LayoutGenerator(s, seed=7)
    bins = [detour_bin(detour_ratio(gen.layout(i), s.path_clearance)) for i in range(4)]
    evaluation = {"A": {"env4": {"outcomes": "scst", "layout_seed": 7}}, "B": {"env4": {"outcomes": "ssss"}}}
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(evaluation))
    out = tmp_path / "detours.json"
    assert (
        scenario_cli(["detours", "env4", "--seed", "7", "--layouts", "4", "--eval", str(path), "--json", str(out)]) == 0
    )
    report = json.loads(out.read_text())
    for k in range(5):  # each class: A's share of successes among its layouts, B won them all
        where = [i for i, b in enumerate(bins) if b == k]
        won = sum("scst"[i] == "s" for i in where)
        assert report["success_by_bin"]["A"][k] == (f"{100 * won / len(where):.0f}%" if where else "-")
        assert report["success_by_bin"]["B"][k] == ("100%" if where else "-")
    assert "does not say its layout seed" in capsys.readouterr().err  # B's entry, from an older fgrl-eval
    assert report["success"] == {"A": "50%", "B": "100%", "any model": "100%"}

    # Models evaluated apart on the same seed: a second file joins; a name already taken gets its file's.
    first, other = tmp_path / "first.json", tmp_path / "other.json"
    first.write_text(json.dumps({"A": evaluation["A"]}))
    other.write_text(json.dumps({"A": {"env4": {"outcomes": "ccss", "layout_seed": 7}}}))
    args = ["detours", "env4", "--seed", "7", "--layouts", "4", "--json", str(out)]
    assert scenario_cli([*args, "--eval", str(first), "--eval", str(other)]) == 0
    report = json.loads(out.read_text())
    assert report["success"] == {"A": "50%", f"{other}:A": "50%", "any model": "75%"}  # s c s t | c c s s
    for k in range(5):
        where = [i for i, b in enumerate(bins) if b == k]
        won = sum("scss"[i] == "s" for i in where)
        assert report["success_by_bin"]["any model"][k] == (f"{100 * won / len(where):.0f}%" if where else "-")
    assert scenario_cli([*args, "--eval", str(other)]) == 0  # one model: no column for the best of one
    assert list(json.loads(out.read_text())["success"]) == ["A"]
    assert scenario_cli(["detours", "env4", "--seed", "8", "--layouts", "4", "--eval", str(path)]) == 2
    assert "layout seed 7, not --seed 8" in capsys.readouterr().err
    assert scenario_cli(["detours", "env4", "--seed", "7", "--layouts", "5", "--eval", str(path)]) == 2
    assert "fewer than --layouts 5" in capsys.readouterr().err
    path.write_text("[1]")
    assert scenario_cli([*args[:6], "--eval", str(first), "--eval", str(path)]) == 2  # the second file is bad
    assert "is not an fgrl-eval JSON" in capsys.readouterr().err
    assert scenario_cli(["detours", "env4", "--eval", str(tmp_path / "none.json")]) == 2
    assert scenario_cli(["detours", "env4", "--layouts", "0"]) == 2


def test_any_success_is_an_episode_some_model_won():
    from fgrl.scenarios.detour import any_success

    assert any_success(["scct", "cstt", "cccs"]) == "ssfs"
    assert any_success(["ct"]) == "ff"


def test_the_shortest_way_is_a_chain_of_free_cells_from_start_to_goal_as_long_as_it_says(tmp_path):
    from fgrl.scenarios.detour import shortest_way

    layout = replace_start(detour_layout((8.0, 5.0), [(5.0, 5.0, 0.5)]), (2.0, 5.0))
    length, way = shortest_way(layout, 0.7)
    assert np.linalg.norm(way[0] - (2.0, 5.0)) < 0.05 and np.linalg.norm(way[-1] - (8.0, 5.0)) < 0.05
    assert float(np.linalg.norm(np.diff(way, axis=0), axis=1).sum()) == pytest.approx(length)
    assert np.linalg.norm(way - (5.0, 5.0), axis=1).min() > 0.5 + 0.7  # it keeps the clearance all the way
    ring = [
        (5 + 1.6 * math.cos(a), 5 + 1.6 * math.sin(a), 0.3) for a in np.linspace(0, 2 * math.pi, 10, endpoint=False)
    ]
    assert shortest_way(detour_layout((8.5, 8.5), ring), 0.7) == (math.inf, None)
    out = tmp_path / "way.png"
    assert scenario_cli(["render", "env4", "--seed", "10000", "--way", "-o", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_the_distance_field_is_the_straight_distance_in_the_open_and_the_way_round_behind_a_disc():
    from fgrl.scenarios.detour import DistanceField, shortest_path_length

    open_field = DistanceField(detour_layout((8.0, 5.0)), 0.5)
    assert open_field(8.0, 5.0) == pytest.approx(0.0, abs=0.05)  # bilinear at the cone's tip: within a cell
    for p in [(2.0, 5.0), (4.3, 7.1), (8.0, 2.0), (1.1, 1.3)]:
        straight = math.dist(p, (8.0, 5.0))
        assert straight - 0.03 <= open_field(*p) <= straight * 1.03 + 0.03
    layout = replace_start(detour_layout((8.0, 5.0), [(5.0, 5.0, 0.5)]), (2.0, 5.0))
    way = DistanceField(layout, 0.7)
    assert way(2.0, 5.0) == pytest.approx(shortest_path_length(layout, 0.7), abs=0.05)
    assert way(2.0, 5.0) > 6.0 * 1.03  # behind the disc the way goes round it
    # inside the clearance (and inside the disc) the field goes on from the nearest free cell
    near, inside = way(5.0, 5.0 - 1.1), way(5.0, 5.0)
    assert math.isfinite(near) and math.isfinite(inside) and abs(near - way(5.0, 5.0 - 1.25)) < 0.2
    # continuous, inside the clearance too: along a line 0.3 m from the disc no 5 cm step changes it by
    # more than 20 cm (there the field follows the grown disc's arc, up to 1.5 times faster than the line)
    track = [way(x, 5.8) for x in np.arange(1.0, 9.0, 0.05)]
    assert max(abs(b - a) for a, b in zip(track, track[1:], strict=False)) < 0.2


def test_the_distance_field_goes_on_from_the_nearest_cell_that_has_a_way_where_none_does():
    from fgrl.scenarios.detour import DistanceField

    ring = [
        (8.5 + 1.6 * math.cos(a), 8.5 + 1.6 * math.sin(a), 0.3) for a in np.linspace(0, 2 * math.pi, 10, endpoint=False)
    ]
    field = DistanceField(detour_layout((8.5, 8.5), ring), 0.7)  # the goal in a ring no 0.7 m disc leaves
    assert field.reachable and field(8.5, 8.5) == pytest.approx(0.0, abs=0.05)
    straight = math.dist((2.0, 2.0), (8.5, 8.5))
    assert straight - 0.05 <= field(2.0, 2.0) <= straight * 1.05  # the ring's inside, then straight on
    nowhere = DistanceField(replace_goal(detour_layout((8.5, 8.5), ring), (7.3, 8.5)), 0.7)  # the goal by a disc
    assert not nowhere.reachable and nowhere(2.0, 2.0) == pytest.approx(math.dist((2.0, 2.0), (7.3, 8.5)), abs=1e-3)


def replace_goal(layout, xy):
    from dataclasses import replace

    return replace(layout, goal=xy)
