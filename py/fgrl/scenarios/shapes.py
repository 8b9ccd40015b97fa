"""Obstacle shapes as 3D meshes, and what a 2D LiDAR sees of them.

Every shape is a trimesh mesh standing on z = 0, its x-y bounding box centred
on the origin. Its footprint is the mesh's cross-section at the LiDAR's
mounting height (trimesh's section), so a shelf on four slender legs appears
as four small squares. The section is taken once per shape; a drawn obstacle
scales it in x and y to the drawn size (scaling in x and y commutes with a
horizontal section, so this is exactly the section of the scaled mesh).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon


class ShapeError(ValueError):
    """A shape that cannot be built or loaded."""


def _extrude(outline: list[tuple[float, float]], height: float) -> trimesh.Trimesh:
    return trimesh.creation.extrude_polygon(Polygon(outline), height)


def _box(sx: float, sy: float, sz: float, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> trimesh.Trimesh:
    m = trimesh.creation.box((sx, sy, sz))
    m.apply_translation((x, y, z + sz / 2))
    return m


def _regular(n: int, radius: float = 0.5, phase: float = 0.0) -> list[tuple[float, float]]:
    return [
        (radius * math.cos(phase + 2 * math.pi * k / n), radius * math.sin(phase + 2 * math.pi * k / n))
        for k in range(n)
    ]


def cylinder() -> trimesh.Trimesh:
    return trimesh.creation.cylinder(
        radius=0.5, height=0.8, sections=32, transform=trimesh.transformations.translation_matrix((0, 0, 0.4))
    )


def box() -> trimesh.Trimesh:
    return _box(1.0, 1.0, 0.8)


def triangular_prism() -> trimesh.Trimesh:
    return _extrude(_regular(3, phase=math.pi / 2), 0.8)


def hexagonal_prism() -> trimesh.Trimesh:
    return _extrude(_regular(6), 0.8)


def pentagonal_prism() -> trimesh.Trimesh:
    return _extrude(_regular(5, phase=math.pi / 2), 0.8)


def octagonal_prism() -> trimesh.Trimesh:
    return _extrude(_regular(8, phase=math.pi / 8), 0.8)


def elliptic_cylinder() -> trimesh.Trimesh:
    """A unit disc of 24 sides; drawn with length and width apart, an ellipse."""
    return _extrude(_regular(24), 0.8)


def l_wall() -> trimesh.Trimesh:
    t = 0.3  # arm thickness, as a fraction of the bounding box
    return _extrude([(0, 0), (1, 0), (1, t), (t, t), (t, 1), (0, 1)], 1.0)


def u_wall() -> trimesh.Trimesh:
    t = 0.25
    return _extrude([(0, 0), (1, 0), (1, 1), (1 - t, 1), (1 - t, t), (t, t), (t, 1), (0, 1)], 1.0)


def dead_end() -> trimesh.Trimesh:
    """A corridor closed at one end, 1 x 1 in its box: walls of a tenth, open along +x."""
    t = 0.1
    return _extrude([(0, 0), (1, 0), (1, t), (t, t), (t, 1 - t), (1, 1 - t), (1, 1), (0, 1)], 1.0)


def bay() -> trimesh.Trimesh:
    """An open bay, 1 x 1 in its box: thin walls (a twelfth) on three sides, as wide as deep."""
    t = 1 / 12
    return _extrude([(0, 0), (1, 0), (1, 1), (1 - t, 1), (1 - t, t), (t, t), (t, 1), (0, 1)], 1.0)


def doorway_wall() -> trimesh.Trimesh:
    """A partition 1 long with a door of 0.4 in its middle: two slabs, 2 m tall."""
    return trimesh.util.concatenate([_box(0.3, 0.04, 2.0, -0.35), _box(0.3, 0.04, 2.0, 0.35)])


def cross() -> trimesh.Trimesh:
    a, b = 1 / 3, 2 / 3
    return _extrude(
        [(a, 0), (b, 0), (b, a), (1, a), (1, b), (b, b), (b, 1), (a, 1), (a, b), (0, b), (0, a), (a, a)], 0.8
    )


def t_block() -> trimesh.Trimesh:
    a, b, t = 0.35, 0.65, 0.35
    return _extrude([(0, 1 - t), (a, 1 - t), (a, 0), (b, 0), (b, 1 - t), (1, 1 - t), (1, 1), (0, 1)], 0.8)


def star() -> trimesh.Trimesh:
    outer, inner = _regular(5, 0.5, math.pi / 2), _regular(5, 0.2, math.pi / 2 + math.pi / 5)
    return _extrude([p for pair in zip(outer, inner, strict=True) for p in pair], 0.8)


def capsule() -> trimesh.Trimesh:
    # A stadium: a bar with round ends, convex with many vertices.
    ends = [(0.25 + 0.25 * math.cos(a), 0.25 * math.sin(a)) for a in np.linspace(-math.pi / 2, math.pi / 2, 9)]
    ends += [(-0.25 - 0.25 * math.cos(a), -0.25 * math.sin(a)) for a in np.linspace(-math.pi / 2, math.pi / 2, 9)]
    return _extrude(ends, 0.8)


def shelf() -> trimesh.Trimesh:
    """A 1.0 x 0.4 m shelf, 1.8 m tall: four 5 cm legs, boards from 0.35 m up."""
    leg = 0.05
    parts = [_box(leg, leg, 1.8, x, y) for x in (-0.475, 0.475) for y in (-0.175, 0.175)]
    parts += [_box(1.0, 0.4, 0.03, 0, 0, z) for z in (0.35, 0.9, 1.45, 1.77)]
    return trimesh.util.concatenate(parts)


def rack() -> trimesh.Trimesh:
    """A two-bay pallet rack, 2.0 x 0.6 m: three pairs of 6 cm uprights, beams from 0.5 m."""
    up = 0.06
    parts = [_box(up, up, 2.5, x, y) for x in (-0.97, 0.0, 0.97) for y in (-0.27, 0.27)]
    parts += [_box(2.0, 0.08, 0.1, 0, y, z) for y in (-0.27, 0.27) for z in (0.5, 1.4)]
    return trimesh.util.concatenate(parts)


def pallet_stack() -> trimesh.Trimesh:
    """Two stacked 1.2 x 0.8 m block pallets; a low scanner sees the upper pallet's blocks."""
    parts = []
    for base in (0.0, 0.144):
        parts += [_box(1.2, 0.1, 0.022, 0, y, base) for y in (-0.35, 0, 0.35)]
        parts += [_box(0.145, 0.1, 0.1, x, y, base + 0.022) for x in (-0.5275, 0, 0.5275) for y in (-0.35, 0, 0.35)]
        parts += [_box(1.2, 0.8, 0.022, 0, 0, base + 0.122)]
    return trimesh.util.concatenate(parts)


def slab() -> trimesh.Trimesh:
    """A slender upright slab, 1 x 0.1 m, 1.2 m tall."""
    return _box(1.0, 0.1, 1.2)


def wall_segment() -> trimesh.Trimesh:
    """A thin factory partition, 1 x 0.1 m, 2 m tall."""
    return _box(1.0, 0.1, 2.0)


BUILTIN = {
    "cylinder": cylinder,
    "box": box,
    "triangular_prism": triangular_prism,
    "hexagonal_prism": hexagonal_prism,
    "pentagonal_prism": pentagonal_prism,
    "octagonal_prism": octagonal_prism,
    "elliptic_cylinder": elliptic_cylinder,
    "l_wall": l_wall,
    "u_wall": u_wall,
    "bay": bay,
    "dead_end": dead_end,
    "doorway_wall": doorway_wall,
    "cross": cross,
    "t_block": t_block,
    "star": star,
    "capsule": capsule,
    "shelf": shelf,
    "rack": rack,
    "pallet_stack": pallet_stack,
    "slab": slab,
    "wall_segment": wall_segment,
}
CIRCULAR = frozenset({"cylinder"})  # sections that are discs, sent as circles when scaled evenly


def centred(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh moved so that its x-y bounding box is centred and it stands on z = 0."""
    lo, hi = mesh.bounds
    m = mesh.copy()
    m.apply_translation((-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]))
    return m


def load_mesh(path: Path) -> trimesh.Trimesh:
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:
        raise ShapeError(f"cannot load mesh {path}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ShapeError(f"mesh {path} has no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ShapeError(f"mesh {path} has non-finite vertices")
    return mesh


def drop_collinear(ring: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """The ring without vertices that lie on the line through their neighbours.

    Sections carry such points where triangles meet, and Box2D (which drops
    them) would no longer match the polygon we checked. Shapely's simplify keeps
    a ring's first point even when it is collinear, so this is done by hand.
    """
    pts = ring
    while len(pts) > 3:
        prev, nxt = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
        e1, e2 = pts - prev, nxt - pts
        cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
        keep = np.abs(cross) > tolerance * np.maximum(scale, 1e-300)
        if keep.all():
            break
        pts = pts[keep] if keep.sum() >= 3 else pts[:3]
    return pts


@dataclass(frozen=True)
class Footprint:
    """A shape's cross-section at one height, in its centred frame [m]."""

    pieces: tuple[np.ndarray, ...]  # exterior rings, (n, 2), counter-clockwise, not closed
    extent: tuple[float, float]  # the whole mesh's x-y bounding box size [m]
    circular: bool
    hull: np.ndarray  # convex hull of all pieces, (n, 2): a cheap first test for clearances

    @property
    def points(self) -> np.ndarray:
        """All pieces' vertices laid end to end."""
        return self._index()[0]

    @property
    def starts(self) -> np.ndarray:
        """Index in points where each piece begins."""
        return self._index()[1]

    @property
    def nxt(self) -> np.ndarray:
        """Index in points of each vertex's successor within its piece."""
        return self._index()[2]

    def _index(self):
        cached = self.__dict__.get("_cached_index")
        if cached is None:
            sizes = np.array([len(r) for r in self.pieces])
            starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
            nxt = np.concatenate([np.roll(np.arange(n), -1) + s for n, s in zip(sizes, starts, strict=True)])
            cached = (np.concatenate(self.pieces), starts, nxt)
            object.__setattr__(self, "_cached_index", cached)
        return cached

    @property
    def empty(self) -> bool:
        return not self.pieces


def section(mesh: trimesh.Trimesh, height: float) -> list[Polygon]:
    """The mesh's cross-section polygons at z = height (trimesh section)."""
    cut = mesh.section(plane_origin=(0.0, 0.0, height), plane_normal=(0.0, 0.0, 1.0))
    if cut is None:
        return []
    planar, _ = cut.to_2D(to_2D=np.eye(4))
    return list(planar.polygons_full)


def footprint_of(mesh: trimesh.Trimesh, height: float, *, circular: bool = False) -> Footprint:
    mesh = centred(mesh)
    lo, hi = mesh.bounds
    pieces = []
    for poly in section(mesh, height):
        ring = shapely.geometry.polygon.orient(shapely.Polygon(poly.exterior), 1.0)
        coords = drop_collinear(np.asarray(ring.exterior.coords)[:-1])
        if len(coords) >= 3 and ring.area > 1e-8:
            pieces.append(coords)
    if pieces:
        hull = shapely.MultiPoint(np.concatenate(pieces)).convex_hull
        hull = shapely.geometry.polygon.orient(hull, 1.0) if hull.geom_type == "Polygon" else None
    hull_ring = np.asarray(hull.exterior.coords)[:-1] if pieces and hull is not None else np.zeros((0, 2))
    return Footprint(tuple(pieces), (float(hi[0] - lo[0]), float(hi[1] - lo[1])), circular, hull_ring)


@lru_cache(maxsize=256)
def builtin_footprint(name: str, height: float) -> Footprint:
    return footprint_of(BUILTIN[name](), height, circular=name in CIRCULAR)


@lru_cache(maxsize=256)
def file_footprint(path: str, height: float, mtime: float) -> Footprint:
    del mtime  # part of the cache key only: an edited file is read again
    return footprint_of(load_mesh(Path(path)), height)


def builtin_mesh(name: str) -> trimesh.Trimesh:
    return centred(BUILTIN[name]())
