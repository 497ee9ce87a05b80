"""Procedural theatre: the ground-truth demo site, as one flat triangle soup with materials.

The Östgöta theatre of the seed paper is not available, so ScanReel builds a stand-in with the
same kind of geometry: a raised stage behind a proscenium arch with a curtain, a stalls floor with
curved rows of dark seats, two horseshoe balcony tiers on columns, a barrel-vaulted ceiling, and a
few high-reflectivity sphere targets (markers) that both default scanner stations can see. It is
built from parametric sheets, boxes and cylinders, each generated vectorised; only the seat rows
and the columns are loops (a few dozen iterations).

Frame and key dimensions (metres; z up, the audience looks towards -y at the stage)::

    x in [-HALF_WIDTH, HALF_WIDTH] = [-10, 10]       side walls at x = +-10
    y in [0, DEPTH] = [0, 26]                        stage back wall y = 0, rear wall y = 26
    z in [0, CEILING_CROWN] = [0, 12]                vault springs at WALL_HEIGHT = 9 from the walls

          y=0        y=7 7.5  y=8                                       y=26
    z=12   .-------------------------------------------------------------.   vault crown
    z=9    |  stage    |arch |                                             |  vault springs
           |  curtain  |     |     balcony 2 (z 7.0)  ______________       |
           |  y=2.5    |     |     balcony 1 (z 4.0)  ______________       |
    z=1    |___________|     |___ stalls floor, seat rows r = 5.5..18 ___|
           stage top z = 1, front y = 8; proscenium opening |x| < 6, z < 8.5

* Stage: y in [0, STAGE_FRONT] = [0, 8], top at STAGE_HEIGHT = 1; curtain at y = 2.5.
* Proscenium wall: y in [7, 7.5]; opening |x| < PROSCENIUM_HALF_WIDTH = 6, straight jambs up to
  z = 6.5, elliptical arch to PROSCENIUM_CROWN = 8.5.
* Stalls: rows of seats on arcs centred at SEAT_ROW_CENTRE = (0, 4) with radii 5.5 ... 18 m,
  |x| < 5.6, central aisle |x| < 0.7. Seats are 0.95 m tall, dark and low-reflectivity (the seed
  paper's chairs, which left holes in its scan).
* Balconies: tier tops at BALCONY_HEIGHTS = (4.0, 7.0), horseshoe fronts (straight sides at
  x = +-6.5 / +-7.5 from y = 11, elliptical back reaching y = 23 / 23.5), 0.9 m parapets, two
  rows of seats each; columns of radius 0.2 under the fronts.
* Free air for camera paths: the central aisle |x| < 0.7 at any height below 3.6 m from y = 9 to
  24, and everything above the seats (z > 1.2) in |x| < 5.5, 9 < y < 18.5 up to z = 8.8.
* Markers: spheres of radius MARKER_RADIUS = 0.2 at MARKER_CENTRES, seen from both
  DEFAULT_STATIONS of :mod:`addon.core.demo`.

Materials are a table (:data:`MATERIALS`) of name, sRGB colour (uint8) and laser reflectivity
(0..1, the fraction of the 1064/532 nm pulse returned by a Lambertian surface). Triangles are
counter-clockwise seen from the side a scanner inside the room sees (normals face into the room
and out of solids).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HALF_WIDTH = 10.0
DEPTH = 26.0
WALL_HEIGHT = 9.0
CEILING_CROWN = 12.0
STAGE_FRONT = 8.0
STAGE_HEIGHT = 1.0
CURTAIN_Y = 2.5
PROSCENIUM_Y = (7.0, 7.5)
PROSCENIUM_HALF_WIDTH = 6.0
PROSCENIUM_SPRING = 6.5
PROSCENIUM_CROWN = 8.5
SEAT_ROW_CENTRE = (0.0, 4.0)
SEAT_ROW_RADII = tuple(5.5 + 0.95 * k for k in range(14))
SEAT_HALF_SPAN = 5.6
AISLE_HALF_WIDTH = 0.7
BALCONY_HEIGHTS = (4.0, 7.0)
BALCONY_SLAB = 0.35
BALCONY_START_Y = 11.0
BALCONY_ELLIPSE_Y = 19.0
BALCONY_FRONT = ((6.5, 4.0), (7.5, 4.5))   # (half width of the sides, depth of the back ellipse)
PARAPET_HEIGHT = 0.9
COLUMN_RADIUS = 0.2
MARKER_RADIUS = 0.2
MARKER_CENTRES = np.array([
    [-8.2, 7.5 + MARKER_RADIUS, 3.0],         # proscenium wall, left pier
    [8.2, 7.5 + MARKER_RADIUS, 4.6],          # proscenium wall, right pier
    [1.5, 5.2, STAGE_HEIGHT + MARKER_RADIUS],  # on the stage floor
    [-HALF_WIDTH + MARKER_RADIUS, 9.6, 2.4],   # left side wall, before the balconies
    [HALF_WIDTH - MARKER_RADIUS, 21.0, 2.2],   # right side wall, under balcony 1
    [-3.0, DEPTH - MARKER_RADIUS, 2.0],        # rear wall, under balcony 1
])


@dataclass(frozen=True)
class Material:
    """A surface type: ``name``, sRGB ``color`` (3 ints 0..255) and laser ``reflectivity`` 0..1."""

    name: str
    color: tuple[int, int, int]
    reflectivity: float


MATERIALS = (
    Material("wall", (214, 200, 176), 0.62),
    Material("ceiling", (232, 226, 210), 0.70),
    Material("floor", (120, 82, 52), 0.40),
    Material("stage", (92, 60, 38), 0.32),
    Material("seat", (64, 14, 20), 0.02),       # dark velvet: the seed paper's dropouts
    Material("curtain", (128, 18, 26), 0.12),
    Material("gilt", (196, 160, 82), 0.55),     # balcony parapets and the proscenium soffit
    Material("column", (226, 222, 214), 0.66),
    Material("marker", (250, 250, 250), 1.00),  # retro-reflective target spheres
)
MATERIAL_INDEX = {m.name: i for i, m in enumerate(MATERIALS)}
MARKER_MATERIAL = MATERIAL_INDEX["marker"]


@dataclass
class Theatre:
    """The ground-truth site.

    Attributes
    ----------
    positions : (n, 3) float64
        Vertex coordinates in metres (frame in the module docstring).
    triangles : (m, 3) int32
        Vertex indices, counter-clockwise seen from the visible side.
    material_ids : (m,) int32
        Row of :attr:`materials` for each triangle.
    materials : tuple of Material
        The material table (:data:`MATERIALS`).
    marker_centres : (k, 3) float64
        Centres of the sphere targets.
    marker_radius : float
        Their radius in metres.
    """

    positions: np.ndarray
    triangles: np.ndarray
    material_ids: np.ndarray
    materials: tuple
    marker_centres: np.ndarray
    marker_radius: float

    @property
    def n_triangles(self) -> int:
        return int(len(self.triangles))

    def reflectivity(self) -> np.ndarray:
        """(m,) float64 laser reflectivity of each triangle."""
        table = np.array([m.reflectivity for m in self.materials])
        return table[self.material_ids]

    def colors(self) -> np.ndarray:
        """(m, 3) uint8 sRGB colour of each triangle."""
        table = np.array([m.color for m in self.materials], dtype=np.uint8)
        return table[self.material_ids]


class _Builder:
    """Collects parts (vertex block, triangle block, material) and joins them once."""

    def __init__(self):
        self.parts = []
        self.n_vertices = 0

    def add(self, positions, triangles, material):
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        self.parts.append((positions, triangles + self.n_vertices,
                           np.full(len(triangles), MATERIAL_INDEX[material], np.int32)))
        self.n_vertices += len(positions)

    def build(self) -> Theatre:
        positions = np.concatenate([p[0] for p in self.parts])
        triangles = np.concatenate([p[1] for p in self.parts]).astype(np.int32)
        material_ids = np.concatenate([p[2] for p in self.parts])
        return Theatre(positions, triangles, material_ids, MATERIALS, MARKER_CENTRES.copy(),
                       MARKER_RADIUS)


def _grid_triangles(nu: int, nv: int) -> np.ndarray:
    """Triangles of an (nu+1) x (nv+1) vertex grid (row-major in u), CCW when du x dv faces out.

    ::

        (i, j+1) c --- d (i+1, j+1)
                 | \\   |
                 |   \\ |
        (i, j)   a --- b (i+1, j)     -> triangles (a, b, c) and (b, d, c)
    """
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b = a + (nv + 1)
    c = a + 1
    d = b + 1
    return np.stack([np.stack([a, b, c], 1), np.stack([b, d, c], 1)], 1).reshape(-1, 3)


def _sheet(builder, surface, nu, nv, material, flip=False):
    """Add the parametric surface ``surface(u, v) -> (..., 3)`` sampled on [0,1]^2.

    The normal is du x dv (``flip`` reverses it). ``nu``, ``nv`` are the cell counts.
    """
    u, v = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    points = surface(u, v).reshape(-1, 3)
    triangles = _grid_triangles(nu, nv)
    if flip:
        triangles = triangles[:, ::-1]
    builder.add(points, triangles, material)


def _cells(length: float, size: float) -> int:
    return max(1, int(np.ceil(length / size)))


# Unit cube corners and its 12 outward CCW triangles (corner k has bits x=k&1, y=k&2, z=k&4).
_CUBE = np.array([[(k >> 0) & 1, (k >> 1) & 1, (k >> 2) & 1] for k in range(8)], dtype=np.float64)
_CUBE_TRIANGLES = np.array([
    [0, 2, 1], [1, 2, 3],  # z = 0, normal -z
    [4, 5, 6], [5, 7, 6],  # z = 1, +z
    [0, 1, 4], [1, 5, 4],  # y = 0, -y
    [2, 6, 3], [3, 6, 7],  # y = 1, +y
    [0, 4, 2], [2, 4, 6],  # x = 0, -x
    [1, 3, 5], [3, 7, 5],  # x = 1, +x
])


def _boxes(builder, centres, sizes, yaw, material):
    """Add k boxes at once: ``centres`` (k, 3) of the bottom face, ``sizes`` (k, 3) or (3,) along
    the box's own (width, depth, height) axes, rotated by ``yaw`` (k,) radians about z."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    k = len(centres)
    sizes = np.broadcast_to(np.asarray(sizes, dtype=np.float64), (k, 3))
    local = (_CUBE - [0.5, 0.5, 0.0])[None] * sizes[:, None, :]          # (k, 8, 3)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    points = np.stack([x, y, local[..., 2]], -1) + centres[:, None, :]
    triangles = _CUBE_TRIANGLES[None] + 8 * np.arange(k)[:, None, None]
    builder.add(points, triangles, material)


def _cylinder(builder, x, y, z0, z1, radius, material, sides=20):
    """Add a vertical capped cylinder (outward normals)."""
    angle = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([x + radius * np.cos(angle), y + radius * np.sin(angle)], 1)
    points = np.concatenate([np.c_[ring, np.full(sides, z0)], np.c_[ring, np.full(sides, z1)],
                             [[x, y, z0], [x, y, z1]]])
    i = np.arange(sides)
    j = (i + 1) % sides
    side = np.concatenate([np.stack([i, j, i + sides], 1), np.stack([j, j + sides, i + sides], 1)])
    bottom = np.stack([np.full(sides, 2 * sides), j, i], 1)
    top = np.stack([np.full(sides, 2 * sides + 1), i + sides, j + sides], 1)
    builder.add(points, np.concatenate([side, bottom, top]), material)


def _sphere(builder, centre, radius, material, n_lat=12, n_lon=24):
    """Add a UV sphere (outward normals); vertices lie on the sphere."""
    theta = np.linspace(0, np.pi, n_lat + 1)          # polar angle from +z
    phi = np.linspace(0, 2 * np.pi, n_lon + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")      # u = theta, v = phi: du x dv faces out
    points = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
    points = points.reshape(-1, 3) * radius + centre
    triangles = _grid_triangles(n_lat, n_lon)
    # Drop the zero-area triangles that collapse at the poles.
    corners = points[triangles]
    area2 = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    builder.add(points, triangles[area2 > 1e-12 * radius * radius], material)


def _vault(x):
    """Ceiling height over x: an elliptical barrel vault from the wall tops to the crown."""
    return WALL_HEIGHT + (CEILING_CROWN - WALL_HEIGHT) * np.sqrt(np.clip(1 - (x / HALF_WIDTH) ** 2, 0, 1))


def _arch(x):
    """Underside of the proscenium opening over |x| < PROSCENIUM_HALF_WIDTH."""
    rise = PROSCENIUM_CROWN - PROSCENIUM_SPRING
    return PROSCENIUM_SPRING + rise * np.sqrt(np.clip(1 - (x / PROSCENIUM_HALF_WIDTH) ** 2, 0, 1))


def _room(b, cell):
    """Floor, side and end walls, the vault, stage box, proscenium wall with its arch, curtain."""
    W, D = HALF_WIDTH, DEPTH
    # Stalls floor (the stage box covers y < STAGE_FRONT); normal +z.
    _sheet(b, lambda u, v: np.stack([-W + 2 * W * u, STAGE_FRONT + (D - STAGE_FRONT) * v, 0 * u], -1),
           _cells(2 * W, cell), _cells(D - STAGE_FRONT, cell), "floor")
    # Side walls, normals into the room.
    for side in (-1.0, 1.0):
        _sheet(b, lambda u, v, s=side: np.stack([s * W + 0 * u, D * u, WALL_HEIGHT * v], -1),
               _cells(D, cell), _cells(WALL_HEIGHT, cell), "wall", flip=side > 0)
    # End walls up to the vault: y = 0 (behind the stage, normal +y) and y = D (normal -y).
    for y, flip in ((0.0, True), (D, False)):
        _sheet(b, lambda u, v, y=y: np.stack([-W + 2 * W * u, y + 0 * u, _vault(-W + 2 * W * u) * v], -1),
               _cells(2 * W, cell), _cells(CEILING_CROWN, cell), "wall", flip=flip)
    # Vault: x across, y along; normal down.
    _sheet(b, lambda u, v: np.stack([-W + 2 * W * u, D * v, _vault(-W + 2 * W * u)], -1),
           _cells(2 * W + 6, cell), _cells(D, cell), "ceiling", flip=True)
    # Stage: top and front face.
    _sheet(b, lambda u, v: np.stack([-W + 2 * W * u, STAGE_FRONT * v, STAGE_HEIGHT + 0 * u], -1),
           _cells(2 * W, cell), _cells(STAGE_FRONT, cell), "stage")
    _sheet(b, lambda u, v: np.stack([-W + 2 * W * u, STAGE_FRONT + 0 * u, STAGE_HEIGHT * v], -1),
           _cells(2 * W, cell), 2, "stage", flip=True)
    # Proscenium wall, auditorium face (y1, normal +y) and stage face (y0, normal -y): two piers
    # from the floor to the vault and the spandrel above the arch.
    pw = PROSCENIUM_HALF_WIDTH
    for y, flip in ((PROSCENIUM_Y[1], False), (PROSCENIUM_Y[0], True)):
        for x0, x1 in ((-W, -pw), (pw, W)):
            _sheet(b, lambda u, v, x0=x0, x1=x1, y=y: np.stack(
                [x0 + (x1 - x0) * u, y + 0 * u, _vault(x0 + (x1 - x0) * u) * v], -1),
                _cells(x1 - x0, cell), _cells(CEILING_CROWN, cell), "wall", flip=not flip)
        _sheet(b, lambda u, v, y=y: np.stack(
            [-pw + 2 * pw * u, y + 0 * u, _arch(-pw + 2 * pw * u) + (_vault(-pw + 2 * pw * u)
                                                                    - _arch(-pw + 2 * pw * u)) * v], -1),
            _cells(2 * pw, cell), _cells(CEILING_CROWN - PROSCENIUM_SPRING, cell), "wall", flip=not flip)
    # Soffit: the jambs and the arch intrados as one strip along the opening's outline, normal in.
    n_out = _cells(2 * (PROSCENIUM_SPRING - STAGE_HEIGHT) + np.pi * pw, cell / 2)

    def outline(u):
        jamb = PROSCENIUM_SPRING - STAGE_HEIGHT
        arc = np.pi * pw / 2 + 0 * u                     # rough arc length, enough to spread samples
        s = u * (2 * jamb + 2 * arc)
        left = s < jamb
        right = s > jamb + 2 * arc
        phi = np.pi * (1 - np.clip((s - jamb) / (2 * arc), 0, 1))
        x = np.where(left, -pw, np.where(right, pw, pw * np.cos(phi)))
        z = np.where(left, STAGE_HEIGHT + s, np.where(right, STAGE_HEIGHT + (2 * jamb + 2 * arc - s),
                                                       _arch(pw * np.cos(phi))))
        return x, z

    def soffit(u, v):
        x, z = outline(u)
        return np.stack([x, PROSCENIUM_Y[0] + (PROSCENIUM_Y[1] - PROSCENIUM_Y[0]) * v, z], -1)

    _sheet(b, soffit, n_out, 1, "gilt", flip=True)
    # Curtain across the opening, gently folded, facing the audience.
    _sheet(b, lambda u, v: np.stack([-pw - 0.5 + (2 * pw + 1) * u,
                                     CURTAIN_Y + 0.12 * np.sin(2 * np.pi * 9 * u),
                                     STAGE_HEIGHT + (PROSCENIUM_CROWN - STAGE_HEIGHT) * v], -1),
           _cells(2 * pw + 1, cell / 6), _cells(PROSCENIUM_CROWN, cell), "curtain", flip=True)


def _seats(b, centres, yaw):
    """Seats (pedestal, cushion, back; 0.95 m tall) at ``centres`` (k, 3) on the floor.

    ``yaw`` (k,) turns each seat's local +y axis, where its back is, away from the stage.
    """
    up = np.array([0.0, 0.0, 1.0])
    back_dir = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], 1)   # local +y, turned
    _boxes(b, centres, (0.30, 0.30, 0.40), yaw, "seat")
    _boxes(b, centres + 0.40 * up, (0.50, 0.48, 0.10), yaw, "seat")
    _boxes(b, centres + 0.27 * back_dir + 0.40 * up, (0.50, 0.08, 0.55), yaw, "seat")


def _stalls(b):
    """Curved rows of seats around SEAT_ROW_CENTRE, split by the central aisle."""
    cx, cy = SEAT_ROW_CENTRE
    for radius in SEAT_ROW_RADII:
        step = 0.56 / radius
        limit = np.arcsin(min(1.0, SEAT_HALF_SPAN / radius))
        angle = np.arange(-limit, limit + 1e-9, step)
        x = cx + radius * np.sin(angle)
        y = cy + radius * np.cos(angle)
        keep = (np.abs(x) > AISLE_HALF_WIDTH + 0.25) & (y > STAGE_FRONT + 1.0) & (y < DEPTH - 2.5)
        if not keep.any():
            continue
        # yaw turns local +y (the seat's back) to point away from the row centre.
        _seats(b, np.c_[x[keep], y[keep], np.zeros(keep.sum())], -angle[keep])


def _balcony_front(half_width, depth, n):
    """Horseshoe front edge of a tier: points (n, 2) and their outward wall points (n, 2)."""
    straight = BALCONY_ELLIPSE_Y - BALCONY_START_Y
    arc = np.pi * 0.5 * (half_width + depth)             # Ramanujan-ish half perimeter
    s = np.linspace(0, 2 * straight + arc, n)
    left = s < straight
    right = s > straight + arc
    phi = np.pi * (1 - np.clip((s - straight) / arc, 0, 1))
    ex, ey = half_width * np.cos(phi), BALCONY_ELLIPSE_Y + depth * np.sin(phi)
    x = np.where(left, -half_width, np.where(right, half_width, ex))
    y = np.where(left, BALCONY_START_Y + s, np.where(right, BALCONY_START_Y + (2 * straight + arc - s), ey))
    # Wall point: straight parts go sideways; the ellipse goes radially out to the wall rectangle.
    dx, dy = np.cos(phi), np.sin(phi)
    with np.errstate(divide="ignore"):
        t = np.minimum(np.where(np.abs(dx) > 1e-12, HALF_WIDTH / np.abs(dx), np.inf),
                       np.where(dy > 1e-12, (DEPTH - BALCONY_ELLIPSE_Y) / dy, np.inf))
    wx = np.where(left, -HALF_WIDTH, np.where(right, HALF_WIDTH, t * dx))
    wy = np.where(left | right, y, BALCONY_ELLIPSE_Y + t * dy)
    return np.stack([x, y], 1), np.stack([wx, wy], 1)


def _with_rear_corners(front, wall):
    """The slab's plan curves: ``front``, ``wall`` (n, 2) with a row added at each rear corner.

    Where the radial wall points pass from a side wall to the rear wall, the quad between them
    would cut the plan corner and leave a triangle of slab missing. The added row's wall point is
    the corner itself and its front point lies on the front polyline's segment there, at the
    corner's fraction of the angle (about the ellipse centre) between the two wall points, so the
    front edge keeps its shape. Returns (n + 2, 2) x2.
    """
    corners = np.array([[-HALF_WIDTH, DEPTH], [HALF_WIDTH, DEPTH]])
    centre = np.array([0.0, BALCONY_ELLIPSE_Y])
    angle = np.arctan2(wall[:, 1] - centre[1], wall[:, 0] - centre[0])      # falls along the curve
    rows_front, rows_wall, at = [], [], []
    for corner in corners:
        corner_angle = np.arctan2(*(corner - centre)[::-1])
        k = int(np.flatnonzero((angle[:-1] > corner_angle) & (angle[1:] < corner_angle))[0])
        t = (angle[k] - corner_angle) / (angle[k] - angle[k + 1])
        rows_front.append(front[k] + t * (front[k + 1] - front[k]))
        rows_wall.append(corner)
        at.append(k + 1)
    return np.insert(front, at, rows_front, axis=0), np.insert(wall, at, rows_wall, axis=0)


def _balconies(b, cell):
    """Two horseshoe tiers: slab top and underside, parapet, two seat rows each, columns below."""
    previous_top = 0.0
    for tier, (z, (half_width, depth)) in enumerate(zip(BALCONY_HEIGHTS, BALCONY_FRONT)):
        n = _cells(2 * (BALCONY_ELLIPSE_Y - BALCONY_START_Y) + np.pi * (half_width + depth) / 2, cell / 2) + 1
        front, wall = _balcony_front(half_width, depth, n)
        outward = wall - front
        outward /= np.linalg.norm(outward, axis=1, keepdims=True)
        nv = _cells(3.5, cell)

        def strip(points_a, points_b, z_a, z_b):
            """(k, 2) x2 plan curves and heights -> a sheet between them, u along, v across."""
            def surface(u, v):
                i = np.rint(u * (len(points_a) - 1)).astype(int)
                pa, pb = points_a[i], points_b[i]
                za, zb = np.broadcast_to(z_a, u.shape), np.broadcast_to(z_b, u.shape)
                return np.stack([pa[..., 0] + (pb[..., 0] - pa[..., 0]) * v,
                                 pa[..., 1] + (pb[..., 1] - pa[..., 1]) * v, za + (zb - za) * v], -1)
            return surface

        # The front curve runs clockwise seen from above (left side, back, right side) and
        # v runs outward, so du x dv points up: keep the top, flip the underside.
        # The slab reaches the wall rectangle's rear corners; the parapet and seats below keep
        # the front curve's own n points.
        slab_front, slab_wall = _with_rear_corners(front, wall)
        _sheet(b, strip(slab_front, slab_wall, z, z), n + 1, nv, "wall")
        _sheet(b, strip(slab_front, slab_wall, z - BALCONY_SLAB, z - BALCONY_SLAB), n + 1, nv,
               "wall", flip=True)
        # Parapet: outer face (front curve, facing the room), inner face, cap.
        inner = front + 0.12 * outward
        lo, hi = z - BALCONY_SLAB, z + PARAPET_HEIGHT
        _sheet(b, strip(front, front, lo, hi), n - 1, 3, "gilt")
        _sheet(b, strip(inner, inner, z, hi), n - 1, 2, "gilt", flip=True)
        _sheet(b, strip(front, inner, hi, hi), n - 1, 1, "gilt")
        # Seats: two rows stepped up behind the parapet, facing inwards (back towards the wall).
        for row, (setback, rise) in enumerate(((0.8, 0.0), (1.75, 0.35))):
            spacing = 0.56
            arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(front, axis=0), axis=1))])
            at = np.arange(0.4, arc[-1] - 0.4, spacing)
            px = np.interp(at, arc, front[:, 0] + setback * outward[:, 0])
            py = np.interp(at, arc, front[:, 1] + setback * outward[:, 1])
            ox = np.interp(at, arc, outward[:, 0])
            oy = np.interp(at, arc, outward[:, 1])
            keep = py > PROSCENIUM_Y[1] + 4.0
            yaw = np.arctan2(-ox, oy)           # local +y -> outward
            if rise > 0:                         # riser under the second row
                _boxes(b, np.c_[px, py, np.full(len(px), z)][keep], (0.56, 0.9, rise), yaw[keep], "wall")
            _seats(b, np.c_[px, py, np.full(len(px), z + rise)][keep], yaw[keep])
        # Columns under the front of the straight sides, standing on the floor or the tier below.
        column_x = half_width + (0.3 if tier else 0.0)
        for y in (12.0, 15.5, BALCONY_ELLIPSE_Y):
            for sx in (-1.0, 1.0):
                _cylinder(b, sx * column_x, y, previous_top, z - BALCONY_SLAB, COLUMN_RADIUS, "column")
        previous_top = z
    # Columns flanking the proscenium, full height.
    for sx in (-1.0, 1.0):
        _cylinder(b, sx * (PROSCENIUM_HALF_WIDTH + 0.6), PROSCENIUM_Y[1] + 0.35, 0.0, WALL_HEIGHT,
                  0.3, "column")


def build_theatre(cell: float = 0.5) -> Theatre:
    """Build the procedural theatre (geometry, materials and markers).

    Parameters
    ----------
    cell : float
        Target edge length in metres of the tessellated walls, floor and vault (smaller gives a
        finer ground-truth mesh; the shape does not change). Must be in (0.05, 5].

    Returns
    -------
    Theatre
        About 60 k triangles at the default ``cell``. Deterministic.
    """
    if not 0.05 < cell <= 5.0:
        raise ValueError(f"theatre cell size must be in (0.05, 5] m, got {cell}")
    b = _Builder()
    _room(b, cell)
    _stalls(b)
    _balconies(b, cell)
    for centre in MARKER_CENTRES:
        _sphere(b, centre, MARKER_RADIUS, "marker")
    return b.build()
