"""Scene geometry, procedural textures and the vectorised renderer behind the synthetic set.

World frame: X right, Y up, Z forward (horizontal), metres, ground plane ``Y = 0``. The camera
sits at ``(0, h, 0)``, pitched about X by ``pitch`` (radians, positive looks up), no roll. Camera
frame: X right, Y down (image rows), Z along the optical axis. Ray directions are scaled so that
their camera-frame Z component is 1; the ray parameter of a hit is then the projective depth Z.

Because the camera has no roll, a pixel ray's world X component depends only on its column and its
world Y and Z components only on its row. Every intersection below is written with (1, W) column
vectors and (H, 1) row vectors, so NumPy broadcasts them into (H, W) only where needed.

Rendering is deferred: every primitive is intersected inside its projected bounding box
(z-buffered, near to far), writing per pixel the ray parameter, a surface id and the texture
coordinates, mip level and Lambertian shading of the winning surface. A second pass, in row
strips that stay in cache, looks the textures up (trilinear, from a mip-mapped atlas whose texels
are fixed in world units, so far textures average out instead of aliasing), applies Koschmieder's
law with the Euclidean distance, adds sensor noise and quantises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

GENERATOR_VERSION = "2"  # 2: sky and far ground at the laser maximum (81.9 m)
MAKE3D_IMAGE_SIZE = (2272, 1704)  # (height, width) in pixels
MAKE3D_GRID_SHAPE = (55, 305)  # (rows, columns)
# Make3D camera for a 1704 x 2272 image, pixels: fx, fy, cx, cy.
MAKE3D_INTRINSICS = (2400.21, 2407.33, 833.72, 1110.71)
MAX_DEPTH = 81.9  # laser maximum range, metres
# Make3D's laser reports its maximum range where it sees nothing (sky, far ground): d = 81.9 m
NO_RETURN_DEPTH = MAX_DEPTH
CATEGORIES = ("forest", "campus", "forest_campus", "indoor")

_TEX = 512  # texels per side of one material tile at mip level 0
_PAD = 2  # wrap-around padding of each mip level inside the atlas
_LEVELS = 10  # 512 -> 1
_LOD_MAX = _LEVELS - 1 - 1e-3
_STRIP = 32  # rows per compose strip (keeps the working set in cache)
_GROUND_EXTENT = 2.0  # metres per tile of every ground / room surface material


# --------------------------------------------------------------------------------------------
# Materials and the texture atlas
# --------------------------------------------------------------------------------------------


def _noise(
    rng: np.random.Generator,
    slope: float,
    fmin: float = 1.0,
    fmax: float = 1e9,
    stretch: tuple[float, float] = (1.0, 1.0),
) -> np.ndarray:
    """Tileable power-law noise, zero mean, unit std, (S, S) float64 (rows = v, columns = u).

    Amplitude ``k**-slope`` for ``fmin <= k <= fmax`` cycles per tile (``k`` after scaling the
    u and v frequencies by ``stretch``: a larger factor shortens the features along that axis).
    """
    ky = np.fft.fftfreq(_TEX)[:, None] * (_TEX * stretch[1])
    kx = np.fft.rfftfreq(_TEX)[None, :] * (_TEX * stretch[0])
    k = np.hypot(kx, ky)
    with np.errstate(divide="ignore"):
        amp = np.where((k >= fmin) & (k <= fmax), k ** (-slope), 0.0)
    shape = amp.shape
    spec = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) * amp
    n = np.fft.irfft2(spec, s=(_TEX, _TEX))
    return (n - n.mean()) / (n.std() + 1e-12)


def _coords(extent: float) -> tuple[np.ndarray, np.ndarray]:
    """World coordinates (metres) of the texel centres of a tile of ``extent`` metres."""
    g = (np.arange(_TEX) + 0.5) * (extent / _TEX)
    return g[None, :], g[:, None]  # u (1, S), v (S, 1)


def _smooth_step(x: np.ndarray, w: float) -> np.ndarray:
    return np.clip(x / w, 0.0, 1.0)


def _bricks(rng: np.random.Generator, extent: float) -> np.ndarray:
    u, v = _coords(extent)
    course, length, mortar = 0.075, 0.25, 0.012
    row = np.floor(v / course)
    shift = (row % 2) * (length / 2)
    bu = (u + shift) % length
    bv = v % course
    edge = np.minimum(np.minimum(bu, length - bu), np.minimum(bv, course - bv))
    brick = _smooth_step(edge - mortar / 2, 0.004)
    jitter = rng.normal(0, 0.12, (round(extent / course) + 1, int(extent / length) + 2))
    col = np.floor((u + shift) / length).astype(int) % jitter.shape[1]
    tone = 1 + jitter[row.astype(int) % jitter.shape[0], col]
    return (0.55 + brick * (tone - 0.55)) * (1 + 0.08 * _noise(rng, 0.5, fmin=30))


def _window(u: np.ndarray, v: np.ndarray, x0: float, x1: float, y0: float, y1: float):
    """(frame mask, glass mask) of one window spanning [x0, x1] x [y0, y1] metres."""
    inside = (u > x0) & (u < x1) & (v > y0) & (v < y1)
    f = 0.07
    glass = (u > x0 + f) & (u < x1 - f) & (v > y0 + f) & (v < y1 - f)
    return inside & ~glass, glass


def _brick_facade(rng: np.random.Generator, extent: float) -> np.ndarray:
    t = _bricks(rng, extent)
    u, v = _coords(extent)
    frame, glass = _window(u, v, 0.85, 2.15, 0.9, 2.5)
    refl = 0.35 + 0.12 * _noise(rng, 1.5, stretch=(1.0, 0.3))
    t = np.where(frame, 1.5, t)
    return np.where(glass, refl, t)


def _concrete_facade(rng: np.random.Generator, extent: float) -> np.ndarray:
    u, v = _coords(extent)
    t = 1 + 0.1 * _noise(rng, 1.0) + 0.05 * _noise(rng, 0.3, fmin=40)
    band = (v > 0.9) & (v < 2.3)
    mull = (u % 1.5) < 0.08
    glass = band & ~mull
    t = np.where(band & mull, 1.25, t)
    t = np.where(glass, 0.3 + 0.1 * _noise(rng, 1.5, stretch=(0.3, 1.0)), t)
    joint = (v % 3.0) < 0.02
    return np.where(joint, 0.6, t)


def _tiles(rng: np.random.Generator, extent: float, size: float, line: float, dark: float):
    u, v = _coords(extent)
    du, dv = u % size, v % size
    edge = np.minimum(np.minimum(du, size - du), np.minimum(dv, size - dv))
    n = round(extent / size)
    tone = 1 + rng.normal(0, 0.06, (n, n))
    tone = tone[(v // size).astype(int) % n, (u // size).astype(int) % n]
    grout = 1 - _smooth_step(edge - line / 2, 0.004)
    return tone * (1 - grout * (1 - dark)) * (1 + 0.06 * _noise(rng, 0.4, fmin=30))


def _planks(rng: np.random.Generator, extent: float) -> np.ndarray:
    u, v = _coords(extent)
    width, length = 0.125, 1.0
    col = np.floor(u / width)
    shift = (col * 0.37 % 1.0) * length
    dv = (v + shift) % length
    du = u % width
    edge = np.minimum(np.minimum(du, width - du), np.minimum(dv, length - dv))
    n = round(extent / width)
    tone = 1 + rng.normal(0, 0.12, (n, 4))
    tone = tone[col.astype(int) % n, np.floor((v + shift) / length).astype(int) % 4]
    grain = 0.12 * _noise(rng, 1.0, fmin=3, stretch=(1.0, 0.08))
    return tone * (1 + grain) * (1 - 0.5 * (1 - _smooth_step(edge - 0.002, 0.003)))


def _material_builders():
    """name -> (extent in metres, builder(rng, extent) -> (S, S) texture around 1)."""

    def mix(*terms):
        def build(rng, extent):
            t = np.ones((_TEX, _TEX))
            for amp, slope, fmin, stretch in terms:
                t = t + amp * _noise(rng, slope, fmin=fmin, stretch=stretch)
            return t

        return build

    def foliage(rng, extent):
        clumps = np.tanh(1.2 * _noise(rng, 1.5, fmin=2))
        leaves = np.tanh(1.5 * _noise(rng, 0.0, fmin=40, fmax=160))  # leaves of 2-8 cm
        return 1 + 0.25 * clumps + 0.45 * leaves

    return {
        # Ground textures are mostly a fine band (grain, blades, leaves of 1-5 cm) over a weak,
        # smooth macro variation: once the grain is sub-pixel the image texture energy drops,
        # unlike scale-invariant 1/f noise whose pixel-scale energy is the same at any range.
        "leaf_litter": (_GROUND_EXTENT, mix((0.12, 2.0, 1, (1, 1)), (0.4, 0.3, 20, (1, 1)))),
        "grass": (_GROUND_EXTENT, mix((0.08, 2.0, 1, (1, 1)), (0.35, 0.0, 40, (1, 1)))),
        "asphalt": (_GROUND_EXTENT, mix((0.05, 2.0, 1, (1, 1)), (0.18, 0.0, 80, (1, 1)))),
        "paving": (_GROUND_EXTENT, lambda r, e: _tiles(r, e, 0.5, 0.015, 0.5)),
        "dirt": (_GROUND_EXTENT, mix((0.12, 2.0, 1, (1, 1)), (0.25, 0.0, 40, (1, 1)))),
        "bark": (1.0, mix((0.3, 0.3, 10, (1, 10)), (0.15, 0.0, 40, (1, 3)))),
        "foliage": (3.0, foliage),
        "brick_facade": (3.0, _brick_facade),
        "concrete_facade": (3.0, _concrete_facade),
        "plaster": (_GROUND_EXTENT, mix((0.05, 1.0, 1, (1, 1)), (0.03, 0.3, 50, (1, 1)))),
        "parquet": (_GROUND_EXTENT, _planks),
        "carpet": (_GROUND_EXTENT, mix((0.05, 1.0, 1, (1, 1)), (0.15, 0.1, 80, (1, 1)))),
        "ceiling": (_GROUND_EXTENT, lambda r, e: _tiles(r, e, 0.5, 0.012, 0.6)),
        "wood": (1.0, mix((0.15, 1.0, 2, (0.1, 1)), (0.05, 0.3, 40, (1, 1)))),
        "metal": (
            1.0,
            mix(
                (0.04, 1.0, 1, (1, 1)),
            ),
        ),
    }


MATERIALS: tuple[str, ...] = tuple(_material_builders())
_MAT = {name: i for i, name in enumerate(MATERIALS)}
_EXTENT = np.array([_material_builders()[m][0] for m in MATERIALS])


@lru_cache(maxsize=1)
def texture_atlas() -> np.ndarray:
    """All material tiles with their mip chains, (n_mat * (S + 2P), W_atlas) float32.

    Row block ``m`` holds material ``m``; mip level ``l`` (side ``S / 2**l``) starts at column
    ``2 S (1 - 2**-l) + 2 P l`` and is padded by ``P`` wrapped texels, so bilinear fetches tile.
    Built from a fixed seed: identical in every process.
    """
    rng = np.random.default_rng(np.random.SeedSequence(20130101))
    builders = _material_builders()
    width = 2 * _TEX + 2 * _PAD * _LEVELS
    atlas = np.ones((len(MATERIALS) * (_TEX + 2 * _PAD), width), np.float32)
    for m, name in enumerate(MATERIALS):
        extent, build = builders[name]
        tex = np.clip(build(rng, extent), 0.05, 3.0).astype(np.float32)
        tex /= tex.mean()
        y0 = m * (_TEX + 2 * _PAD)
        x0 = 0
        for _level in range(_LEVELS):
            side = tex.shape[0]
            atlas[y0 : y0 + side + 2 * _PAD, x0 : x0 + side + 2 * _PAD] = np.pad(
                tex, _PAD, mode="wrap"
            )
            x0 += side + 2 * _PAD
            if side > 1:
                tex = cv2.resize(tex, (side // 2, side // 2), interpolation=cv2.INTER_AREA)
    return atlas


# --------------------------------------------------------------------------------------------
# Camera and rays
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Camera:
    """Pinhole camera. ``image_size`` is (H, W); intrinsics in pixels; height in m; pitch in rad."""

    image_size: tuple[int, int]
    height: float
    pitch: float

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels: the Make3D camera scaled to ``image_size``."""
        h, w = self.image_size
        fx, fy, cx, cy = MAKE3D_INTRINSICS
        sx, sy = w / MAKE3D_IMAGE_SIZE[1], h / MAKE3D_IMAGE_SIZE[0]
        return fx * sx, fy * sy, cx * sx, cy * sy

    def project(self, pts: np.ndarray) -> tuple[np.ndarray | None, float]:
        """World points (N, 3) -> (pixel (x, y) (N, 2), least projective depth Z in m).

        The pixels are None if a point lies behind the camera.
        """
        fx, fy, cx, cy = self.intrinsics
        s, c = math.sin(self.pitch), math.cos(self.pitch)
        x = pts[:, 0]
        yr = pts[:, 1] - self.height
        zc = s * yr + c * pts[:, 2]
        if np.any(zc < 1e-3):
            return None, 0.0
        yc = -c * yr + s * pts[:, 2]
        return np.stack([cx + fx * x / zc, cy + fy * yc / zc], axis=1), float(zc.min())


@dataclass
class Rays:
    """A separable bundle of rays through pixel columns ``xs`` and rows ``ys``.

    ``dx`` (1, W), ``dy`` (H, 1), ``dz`` (H, 1): world direction with camera-frame Z = 1.
    ``xn`` (1, W), ``yn`` (H, 1): normalised camera coordinates; ``norm2`` (H, W) = |d|^2.
    """

    xs: np.ndarray
    ys: np.ndarray
    xn: np.ndarray
    yn: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    norm2: np.ndarray
    log2_norm2: np.ndarray

    def index_range(self, lo: float, hi: float, axis: int) -> tuple[int, int]:
        """Indices of the rays whose pixel coordinate lies in [lo, hi] (axis 0 rows, 1 cols)."""
        coords = self.ys if axis == 0 else self.xs
        return int(np.searchsorted(coords, lo, "left")), int(np.searchsorted(coords, hi, "right"))


@lru_cache(maxsize=4)
def _normalised(xs_key: tuple, ys_key: tuple, intr: tuple, dtype: str):
    xs = np.linspace(*xs_key)
    ys = np.linspace(*ys_key)
    fx, fy, cx, cy = intr
    xn = ((xs - cx) / fx).astype(dtype)[None, :]
    yn = ((ys - cy) / fy).astype(dtype)[:, None]
    norm2 = (xn * xn + yn * yn + 1).astype(dtype)
    return xs, ys, xn, yn, norm2, np.log2(norm2)


def make_rays(cam: Camera, shape: tuple[int, int], dtype: str = "float32") -> Rays:
    """Rays through the centres of a ``shape`` = (rows, cols) grid of cells covering the image.

    With ``shape == cam.image_size`` these are the pixel centres (pixel j at x = j).
    """
    h, w = cam.image_size
    r, c = shape
    # Cell centres in pixel coordinates: ((i + 0.5) * H / R - 0.5).
    xs_key = (0.5 * w / c - 0.5, (c - 0.5) * w / c - 0.5, c)
    ys_key = (0.5 * h / r - 0.5, (r - 0.5) * h / r - 0.5, r)
    xs, ys, xn, yn, norm2, log2_norm2 = _normalised(xs_key, ys_key, cam.intrinsics, dtype)
    s, co = math.sin(cam.pitch), math.cos(cam.pitch)
    dy = (s - co * yn).astype(dtype)
    dz = (co + s * yn).astype(dtype)
    return Rays(xs, ys, xn, yn, xn, dy, dz, norm2, log2_norm2)


# --------------------------------------------------------------------------------------------
# Primitives
# --------------------------------------------------------------------------------------------

_INF = np.float32(np.inf)


@dataclass
class Light:
    """Directional sun/lamp (unit vector towards the light) plus ambient, linear units."""

    direction: tuple[float, float, float]
    sun: float
    ambient: float

    def shade(self, nx, ny, nz):
        lx, ly, lz = self.direction
        lam = np.maximum(nx * lx + ny * ly + nz * lz, 0)
        return self.ambient * (0.75 + 0.25 * ny) + self.sun * lam


@dataclass
class Prim:
    """Base of the vertical primitives; ``sid`` is its surface id (set by the scene)."""

    material: str
    colour: tuple[float, float, float]  # linear RGB albedo
    offset: tuple[float, float] = (0.0, 0.0)  # texture offset, texels
    sid: int = 0

    def corners(self) -> np.ndarray:  # (8, 3) world bounding box corners
        raise NotImplementedError

    def distance(self) -> float:
        c = self.corners()
        return float(np.hypot(c[:, 0].mean(), c[:, 2].mean()))


def _box_corners(x0, x1, y0, y1, z0, z1) -> np.ndarray:
    return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], float)


@dataclass
class Cylinder(Prim):
    """Vertical cylinder (trunk, post): centre (cx, cz), radius r, from y0 to y1 metres."""

    cx: float = 0.0
    cz: float = 0.0
    r: float = 0.2
    y0: float = 0.0
    y1: float = 5.0

    def corners(self):
        return _box_corners(
            self.cx - self.r, self.cx + self.r, self.y0, self.y1, self.cz - self.r, self.cz + self.r
        )

    def hit(self, h, dx, dy, dz):
        ox, oz = -self.cx, -self.cz
        a = dx * dx + dz * dz
        b = (ox * dx) + (oz * dz)  # half of the usual b
        c = ox * ox + oz * oz - self.r * self.r
        disc = b * b - a * c
        t = (-b - np.sqrt(np.maximum(disc, 0))) / a
        y = h + t * dy
        ok = (disc >= 0) & (y >= self.y0) & (y <= self.y1) & (t > 0)
        return np.where(ok, t, _INF), None

    def surface(self, px, py, pz, aux):
        nx = (px - self.cx) / self.r
        nz = (pz - self.cz) / self.r
        u = np.arctan2(nz, nx) * self.r
        return u, py, nx, np.zeros_like(nx), nz


@dataclass
class Ellipsoid(Prim):
    """Axis-aligned ellipsoid (canopy, bush): centre (cx, cy, cz), radii (rx, ry, rz)."""

    cx: float = 0.0
    cy: float = 0.0
    cz: float = 0.0
    rx: float = 1.0
    ry: float = 1.0
    rz: float = 1.0

    def corners(self):
        return _box_corners(
            self.cx - self.rx,
            self.cx + self.rx,
            max(self.cy - self.ry, 0.0),
            self.cy + self.ry,
            self.cz - self.rz,
            self.cz + self.rz,
        )

    def hit(self, h, dx, dy, dz):
        ox, oy, oz = -self.cx / self.rx, (h - self.cy) / self.ry, -self.cz / self.rz
        ex, ey, ez = dx / self.rx, dy / self.ry, dz / self.rz
        a = ex * ex + (ey * ey + ez * ez)
        b = ox * ex + (oy * ey + oz * ez)
        c = ox * ox + oy * oy + oz * oz - 1.0
        disc = b * b - a * c
        t = (-b - np.sqrt(np.maximum(disc, 0))) / a
        y = h + t * dy
        ok = (disc >= 0) & (t > 0) & (y >= 0)
        return np.where(ok, t, _INF), None

    def surface(self, px, py, pz, aux):
        qx, qy, qz = (px - self.cx) / self.rx, (py - self.cy) / self.ry, (pz - self.cz) / self.rz
        nx, ny, nz = qx / self.rx, qy / self.ry, qz / self.rz
        inv = 1 / np.sqrt(nx * nx + ny * ny + nz * nz)
        u = np.arctan2(qz, qx) * (0.5 * (self.rx + self.rz))
        return u, py, nx * inv, ny * inv, nz * inv


@dataclass
class Box(Prim):
    """Box on the ground, yawed by ``yaw`` rad about Y: centre (cx, cz), half sizes, y0..y1."""

    cx: float = 0.0
    cz: float = 0.0
    hx: float = 1.0
    hz: float = 1.0
    y0: float = 0.0
    y1: float = 1.0
    yaw: float = 0.0

    def corners(self):
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        pts = []
        for lx in (-self.hx, self.hx):
            for lz in (-self.hz, self.hz):
                # inverse of the local transform x' = dx c - dz s, z' = dx s + dz c
                wx = self.cx + lx * c + lz * s
                wz = self.cz - lx * s + lz * c
                pts += [[wx, self.y0, wz], [wx, self.y1, wz]]
        return np.array(pts, float)

    def hit(self, h, dx, dy, dz):
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ox = -self.cx * c + self.cz * s
        oz = -self.cx * s - self.cz * c
        with np.errstate(divide="ignore", invalid="ignore"):
            ix = 1 / (dx * c - dz * s)
            iz = 1 / (dx * s + dz * c)
            iy = 1 / dy
            ax, bx = (-self.hx - ox) * ix, (self.hx - ox) * ix
            az, bz = (-self.hz - oz) * iz, (self.hz - oz) * iz
            ay, by = (self.y0 - h) * iy, (self.y1 - h) * iy
        txn, txf = np.minimum(ax, bx), np.maximum(ax, bx)
        tzn, tzf = np.minimum(az, bz), np.maximum(az, bz)
        tyn, tyf = np.minimum(ay, by), np.maximum(ay, by)
        tn = np.maximum(np.maximum(txn, tzn), tyn)
        tf = np.minimum(np.minimum(txf, tzf), tyf)
        ok = (tf >= tn) & (tn > 0)
        return np.where(ok, tn, _INF), (txn, tzn)

    def surface(self, px, py, pz, aux):
        txn, tzn, tn = aux
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx = (px - self.cx) * c - (pz - self.cz) * s
        lz = (px - self.cx) * s + (pz - self.cz) * c
        fx = txn >= tn
        fz = ~fx & (tzn >= tn)
        fy = ~fx & ~fz
        sx = np.where(lx > 0, 1.0, -1.0).astype(px.dtype)
        sz = np.where(lz > 0, 1.0, -1.0).astype(px.dtype)
        # Local face normals (x', y, z') -> world (x, z): x' axis (c, -s), z' axis (s, c).
        nlx = np.where(fx, sx, 0).astype(px.dtype)
        nlz = np.where(fz, sz, 0).astype(px.dtype)
        ny = np.where(fy, np.where(py > 0.5 * (self.y0 + self.y1), 1.0, -1.0), 0).astype(px.dtype)
        nx = nlx * c + nlz * s
        nz = -nlx * s + nlz * c
        u = np.where(fx, lz, lx)
        v = np.where(fy, lz, py)
        return u, v, nx, ny, nz


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------


@dataclass
class Surface:
    """One entry of the per-image surface table (index = surface id; 0 is the sky)."""

    material: str
    colour: tuple[float, float, float]


@dataclass
class Scene:
    """Everything needed to render one image; all lengths in metres, angles in radians."""

    category: str
    camera: Camera
    light: Light
    beta: float  # scattering coefficient, 1/m
    airlight: tuple[float, float, float]  # linear RGB
    exposure: float
    noise_sigma: float  # sensor noise std on the [0, 1] gamma-encoded scale
    noise_offset: int
    surfaces: list[Surface] = field(default_factory=list)
    prims: list[Prim] = field(default_factory=list)
    # outdoor ground: strips across direction ``road_yaw`` (road, then walk, else lawn)
    road_yaw: float = 0.0
    road_centre: float = 0.0
    road_half: float = -1.0
    walk_width: float = 0.0
    ground_offset: tuple[float, float] = (0.0, 0.0)
    # indoor room: x in [room[0], room[1]], y in [0, room[2]], z in [-0.5, room[3]]
    room: tuple[float, float, float, float] | None = None


_ALBEDO = {
    "leaf_litter": (0.20, 0.14, 0.08),
    "dirt": (0.28, 0.21, 0.14),
    "grass": (0.09, 0.19, 0.05),
    "asphalt": (0.11, 0.11, 0.12),
    "paving": (0.36, 0.34, 0.31),
    "bark": (0.15, 0.11, 0.08),
    "foliage": (0.07, 0.16, 0.05),
    "brick_facade": (0.42, 0.20, 0.13),
    "concrete_facade": (0.45, 0.44, 0.42),
    "plaster": (0.62, 0.60, 0.56),
    "parquet": (0.42, 0.27, 0.14),
    "carpet": (0.25, 0.22, 0.24),
    "ceiling": (0.72, 0.72, 0.70),
    "wood": (0.36, 0.23, 0.12),
    "metal": (0.24, 0.25, 0.27),
}


class _Builder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.surfaces: list[Surface] = [Surface("plaster", (0.0, 0.0, 0.0))]  # sky
        self.prims: list[Prim] = []

    def colour(self, material: str, spread: float = 0.12) -> tuple[float, float, float]:
        base = np.array(_ALBEDO[material]) * self.rng.uniform(0.8, 1.2)
        return tuple(float(x) for x in base * self.rng.uniform(1 - spread, 1 + spread, 3))

    def surface(self, material: str, colour=None) -> int:
        self.surfaces.append(Surface(material, colour or self.colour(material)))
        return len(self.surfaces) - 1

    def add(self, prim: Prim) -> None:
        if len(self.surfaces) >= 255:  # surface ids are uint8
            return
        prim.offset = tuple(self.rng.uniform(0, _TEX, 2))
        prim.sid = self.surface(prim.material, prim.colour)
        self.prims.append(prim)

    def clear_of_camera(self, pts_xz: np.ndarray, margin: float) -> bool:
        return bool(np.all(np.hypot(pts_xz[:, 0], pts_xz[:, 1]) > margin))

    def tree(self, x: float, z: float, scale: float = 1.0) -> None:
        rng = self.rng
        r = rng.uniform(0.1, 0.4) * scale
        if math.hypot(x, z) < r + 0.8:
            return
        base = rng.uniform(2.6, 7.0) * scale
        ry = rng.uniform(1.8, 5.0) * scale
        rxz = rng.uniform(1.5, 4.0) * scale
        self.add(Cylinder("bark", self.colour("bark"), cx=x, cz=z, r=r, y0=0.0, y1=base + ry))
        if math.hypot(x, z) > rxz + 0.5 or base > 2.4:
            green = self.colour("foliage", 0.25)
            self.add(Ellipsoid("foliage", green, cx=x, cy=base + ry, cz=z, rx=rxz, ry=ry, rz=rxz))

    def bush(self, x: float, z: float) -> None:
        rng = self.rng
        rx, ry = rng.uniform(0.4, 1.5), rng.uniform(0.4, 1.2)
        if math.hypot(x, z) < rx + 1.0:
            return
        self.add(
            Ellipsoid(
                "foliage", self.colour("foliage", 0.25), cx=x, cy=0.0, cz=z, rx=rx, ry=ry, rz=rx
            )
        )

    def building(self, s: float, a: float, half_s: float, half_a: float, height: float, yaw: float):
        """Building centred at road-frame (across s, along a), aligned with the road."""
        x = s * math.cos(yaw) + a * math.sin(yaw)
        z = -s * math.sin(yaw) + a * math.cos(yaw)
        mat = "brick_facade" if self.rng.random() < 0.55 else "concrete_facade"
        box = Box(
            mat,
            self.colour(mat, 0.08),
            cx=x,
            cz=z,
            hx=half_s,
            hz=half_a,
            y0=0.0,
            y1=height,
            yaw=yaw,
        )
        # keep the camera 2 m clear of the box
        c, sn = math.cos(yaw), math.sin(yaw)
        lx, lz = -x * c + z * sn, -x * sn - z * c
        if abs(lx) < half_s + 2.0 and abs(lz) < half_a + 2.0:
            return
        self.add(box)


def _road_layout(b: _Builder, scene: Scene, road_half: float) -> None:
    rng = b.rng
    scene.road_yaw = float(rng.uniform(-0.35, 0.35))
    scene.road_half = road_half
    scene.walk_width = float(rng.uniform(1.5, 3.0))
    scene.road_centre = float(
        rng.uniform(-(road_half + scene.walk_width + 3), road_half + scene.walk_width + 3)
    )


def _to_world(s: float, a: float, yaw: float) -> tuple[float, float]:
    return s * math.cos(yaw) + a * math.sin(yaw), -s * math.sin(yaw) + a * math.cos(yaw)


def _outdoor(b: _Builder, scene: Scene, category: str) -> None:
    rng = b.rng
    if category == "forest":
        b.surface("leaf_litter")
        b.surface("dirt")
        b.surface("dirt")
        if rng.random() < 0.5:
            scene.road_yaw = float(rng.uniform(-0.4, 0.4))
            scene.road_half = float(rng.uniform(0.6, 1.5))
            scene.road_centre = float(rng.uniform(-3, 3))
        n_trees = int(rng.integers(45, 90))
        xs = rng.uniform(-35, 35, n_trees)
        zs = rng.uniform(2.0, 85, n_trees)
        for k in range(int(rng.integers(2, 5))):  # a few near trunks, left and right
            xs[k] = rng.choice([-1, 1]) * rng.uniform(0.8, 6.0)
            zs[k] = rng.uniform(2.0, 10.0)
        for x, z in zip(xs, zs, strict=True):
            b.tree(float(x), float(z))
        for _ in range(int(rng.integers(8, 25))):
            b.bush(float(rng.uniform(-25, 25)), float(rng.uniform(3, 50)))
        return

    b.surface("grass")  # 1 lawn
    b.surface("paving")  # 2 walk
    b.surface("asphalt")  # 3 road
    _road_layout(b, scene, float(rng.uniform(3.0, 4.5)))
    yaw, sc = scene.road_yaw, scene.road_centre
    edge = scene.road_half + scene.walk_width
    n_build = int(rng.integers(3, 8)) if category == "campus" else int(rng.integers(1, 4))
    for _ in range(n_build):
        side = rng.choice([-1.0, 1.0])
        half_s = rng.uniform(5, 10)
        s = sc + side * (edge + rng.uniform(2, 14) + half_s)
        a = rng.uniform(8, 80)
        b.building(s, a, half_s, rng.uniform(5, 20), rng.uniform(6, 24), yaw + rng.normal(0, 0.03))
    if rng.random() < 0.7:  # a building across the end of the view
        a = rng.uniform(40, 75)
        b.building(
            sc + rng.uniform(-20, 20),
            a,
            rng.uniform(15, 35),
            rng.uniform(5, 10),
            rng.uniform(8, 25),
            yaw,
        )
    # lamp posts along one or both road edges
    for side in ([-1.0], [1.0], [-1.0, 1.0])[int(rng.integers(0, 3))]:
        gap = rng.uniform(15, 30)
        for a in np.arange(rng.uniform(3, 15), 80, gap):
            x, z = _to_world(sc + side * (scene.road_half + 0.4), float(a), yaw)
            if math.hypot(x, z) > 1.0:
                b.add(
                    Cylinder(
                        "metal",
                        b.colour("metal"),
                        cx=x,
                        cz=z,
                        r=0.08,
                        y0=0.0,
                        y1=float(rng.uniform(4, 6)),
                    )
                )
    n_trees = int(rng.integers(4, 12)) if category == "campus" else int(rng.integers(25, 55))
    for _ in range(n_trees):
        side = rng.choice([-1.0, 1.0])
        s = sc + side * (edge + rng.uniform(1, 25))
        a = rng.uniform(3, 80)
        x, z = _to_world(float(s), float(a), yaw)
        b.tree(x, z, 1.0 if category == "forest_campus" else 0.8)
    for _ in range(int(rng.integers(3, 12))):
        s = sc + rng.choice([-1.0, 1.0]) * (edge + rng.uniform(0.5, 10))
        x, z = _to_world(float(s), float(rng.uniform(3, 50)), yaw)
        b.bush(x, z)


def _indoor(b: _Builder, scene: Scene) -> None:
    rng = b.rng
    width = rng.uniform(4, 10)
    x_left = -rng.uniform(1.0, width - 1.0)
    depth = rng.uniform(5, 15)
    height = rng.uniform(2.5, 3.5)
    scene.room = (float(x_left), float(x_left + width), float(height), float(depth))
    floor = str(rng.choice(["parquet", "carpet", "paving"]))
    b.surface(floor)  # 1 floor
    b.surface("ceiling")  # 2 ceiling
    wall = b.colour("plaster", 0.15)
    for _ in range(4):  # 3 left, 4 right, 5 back, 6 front
        b.surface("plaster", tuple(c * rng.uniform(0.9, 1.1) for c in wall))
    x0, x1 = scene.room[0], scene.room[1]
    for _ in range(int(rng.integers(3, 10))):
        kind = rng.random()
        if kind < 0.4:  # table
            hx, hz, top = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.5), rng.uniform(0.7, 0.8)
        elif kind < 0.8:  # cabinet
            hx, hz, top = rng.uniform(0.3, 1.0), rng.uniform(0.2, 0.35), rng.uniform(0.9, 2.0)
        else:  # shelf
            hx, hz, top = rng.uniform(0.4, 1.2), rng.uniform(0.15, 0.25), rng.uniform(1.5, 2.2)
        cx = rng.uniform(x0 + hx, x1 - hx) if x1 - x0 > 2 * hx else 0.5 * (x0 + x1)
        cz = rng.uniform(1.5 + hz, depth - hz)
        mat = "wood" if rng.random() < 0.7 else "metal"
        box = Box(
            mat,
            b.colour(mat),
            cx=cx,
            cz=cz,
            hx=hx,
            hz=hz,
            y0=0.0,
            y1=top,
            yaw=float(rng.normal(0, 0.15)),
        )
        if abs(cx) < hx + 0.6 and cz - hz < 1.2:
            continue
        b.add(box)
    for _ in range(int(rng.integers(1, 4))):  # doors, boards and pictures on the walls
        w, hgt = rng.uniform(0.6, 1.5), rng.uniform(0.6, 2.1)
        y0 = rng.uniform(0.0, max(height - hgt - 0.1, 0.01))
        mat = str(rng.choice(["wood", "plaster", "metal"]))
        col = b.colour(mat, 0.3)
        if rng.random() < 0.5:  # back wall
            cx = rng.uniform(x0 + w, x1 - w) if x1 - x0 > 2 * w else 0.5 * (x0 + x1)
            b.add(Box(mat, col, cx=cx, cz=depth - 0.02, hx=w / 2, hz=0.03, y0=y0, y1=y0 + hgt))
        else:
            xw = x0 + 0.02 if rng.random() < 0.5 else x1 - 0.02
            b.add(
                Box(
                    mat,
                    col,
                    cx=xw,
                    cz=rng.uniform(1.5, depth - w),
                    hx=0.03,
                    hz=w / 2,
                    y0=y0,
                    y1=y0 + hgt,
                )
            )


def sample_scene(
    rng: np.random.Generator, category: str, image_size: tuple[int, int] = MAKE3D_IMAGE_SIZE
) -> Scene:
    """Draw a random scene of ``category`` (one of :data:`CATEGORIES`) from ``rng``."""
    indoor = category == "indoor"
    cam = Camera(
        image_size,
        float(rng.uniform(1.4, 1.7) if indoor else rng.uniform(1.5, 1.8)),
        float(rng.uniform(-0.06, 0.08)),
    )
    elev = rng.uniform(0.9, 1.45) if indoor else rng.uniform(0.35, 1.1)
    az = rng.uniform(0, 2 * math.pi)
    direction = (math.cos(elev) * math.sin(az), math.sin(elev), math.cos(elev) * math.cos(az))
    if indoor:
        light = Light(direction, float(rng.uniform(0.4, 0.7)), float(rng.uniform(0.45, 0.7)))
        beta = float(rng.uniform(0.001, 0.005))
        grey, tint = rng.uniform(0.45, 0.75), rng.uniform(-0.03, 0.05)
    else:
        forest = category == "forest"
        light = Light(
            direction,
            float(rng.uniform(0.6, 1.0) if forest else rng.uniform(0.8, 1.2)),
            float(rng.uniform(0.3, 0.5)),
        )
        beta = float(rng.uniform(0.01, 0.05))
        grey, tint = rng.uniform(0.6, 0.9), rng.uniform(0.03, 0.15)
    # bluish grey airlight: blue raised, red lowered by the random tint
    airlight = (grey * (1 - tint), grey * (1 - 0.3 * tint), grey * (1 + 0.5 * tint))
    airlight = tuple(float(min(c, 0.98)) for c in airlight)
    scene = Scene(
        category,
        cam,
        light,
        beta,
        airlight,
        exposure=float(rng.uniform(0.85, 1.15)),
        noise_sigma=float(rng.uniform(0.004, 0.012)),
        noise_offset=int(rng.integers(0, 1 << 16)),
        ground_offset=tuple(rng.uniform(0, _TEX, 2)),
    )
    b = _Builder(rng)
    if indoor:
        _indoor(b, scene)
    else:
        _outdoor(b, scene, category)
    scene.surfaces, scene.prims = b.surfaces, b.prims
    scene.prims.sort(key=lambda p: p.distance())  # near to far: fewer overwritten pixels
    return scene


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


@dataclass
class GBuffer:
    """Per-ray results of tracing: (H, W) arrays (fields only when ``with_fields``)."""

    t: np.ndarray  # projective depth Z of the hit, m (inf: nothing hit)
    sid: np.ndarray  # uint8 surface id (0: sky)
    u: np.ndarray | None = None  # level-0 texel coordinates, wrapped to [0, S)
    v: np.ndarray | None = None
    lod: np.ndarray | None = None  # mip level (float)
    shade: np.ndarray | None = None  # Lambertian irradiance factor


def _wrap(x: np.ndarray) -> np.ndarray:
    """``x mod S`` in place (float; ``np.mod`` is several times slower)."""
    f = x * (1.0 / _TEX)
    np.floor(f, out=f)
    f *= _TEX
    x -= f
    return x


def _lod(texels_per_pixel: np.ndarray) -> np.ndarray:
    return np.clip(np.log2(np.maximum(texels_per_pixel, 1.0)), 0.0, _LOD_MAX)


def _trace_environment(scene: Scene, rays: Rays, g: GBuffer, focal: float, sl: slice) -> None:
    """Ground plane (outdoor) or room (indoor) for the rows ``sl``: every ray hits or is sky.

    Dense but separable: ``dx`` is per column, ``dy``/``dz`` per row.
    """
    h = scene.camera.height
    dx, dy, dz = rays.dx, rays.dy[sl], rays.dz[sl]
    dtype = dx.dtype
    fields = g.u is not None
    k = _TEX / _GROUND_EXTENT
    if scene.room is None:
        with np.errstate(divide="ignore"):
            t = np.where(dy < 0, -h / dy, np.inf).astype(dtype)  # (h, 1)
        g.t[sl] = t
        below = dy[:, 0] < 0
        if not below.any():
            return
        sub = slice(sl.start + int(np.argmax(below)), sl.stop)  # ground rows are at the bottom
        t = t[sub.start - sl.start :]
        dy, dz = rays.dy[sub], rays.dz[sub]
        c, s = math.cos(scene.road_yaw), math.sin(scene.road_yaw)
        # ground point (x, z) = (dx t, dz t); texel coordinates across / along the road
        across = (dx * (c * k)) * t
        across -= (dz * t) * (s * k)
        dist = np.abs(across - scene.road_centre * k)
        walk = dist < (scene.road_half + scene.walk_width) * k
        road = dist < scene.road_half * k
        sid = walk.view(np.uint8) + road.view(np.uint8)
        sid += np.uint8(1)  # 1 lawn, 2 walk, 3 road
        g.sid[sub] = sid
        if not fields:
            return
        across += scene.ground_offset[0]
        g.u[sub] = _wrap(across)
        along = (dx * (s * k)) * t
        along += (dz * t) * (c * k) + scene.ground_offset[1]
        g.v[sub] = _wrap(along)
        # footprint on the ground: Euclidean distance / (f cos) = norm2 * h / (f dy^2)
        lod = rays.log2_norm2[sub] + np.log2(h * k / focal / (dy * dy)).astype(dtype)
        g.lod[sub] = np.clip(lod, 0.0, _LOD_MAX, out=lod)
        g.shade[sub] = scene.light.shade(0.0, 1.0, 0.0)
        return

    xl, xr, ceil, depth = scene.room
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, xr / dx, xl / dx)  # (1, W)
        ty = np.where(dy > 0, (ceil - h) / dy, -h / dy)  # (h, 1)
        tz = np.where(dz > 0, depth / dz, -0.5 / dz)
    tx = np.where(np.isfinite(tx) & (tx > 0), tx, np.inf).astype(dtype)
    tyz = np.minimum(ty, tz).astype(dtype)
    side = tx < tyz  # (h, W) a side wall is nearer than floor/ceiling/back
    t = np.where(side, tx, tyz)
    g.t[sl] = t
    sid_x = np.where(dx > 0, 4, 3).astype(np.uint8)
    sid_yz = np.where(ty < tz, np.where(dy > 0, 2, 1), np.where(dz > 0, 5, 6)).astype(np.uint8)
    sid = np.where(side, sid_x, sid_yz)
    g.sid[sl] = sid
    if not fields:
        return
    px = dx * t
    py = h + dy * t
    pz = dz * t
    floorceil = (ty < tz) & ~side
    g.u[sl] = _wrap(np.where(side, pz, px) * k + scene.ground_offset[0])
    g.v[sl] = _wrap(np.where(floorceil, pz, py) * k + scene.ground_offset[1])
    # |n . d| per face: side walls |dx|, floor/ceiling |dy|, back/front |dz|
    ndot = np.where(side, np.abs(dx), np.where(floorceil, np.abs(dy), np.abs(dz)))
    g.lod[sl] = _lod(t * rays.norm2[sl] * (k / focal) / np.maximum(ndot, 1e-3))
    lt = scene.light
    shades = np.array(
        [
            0.0,
            lt.shade(0, 1, 0),
            lt.shade(0, -1, 0) + 0.25,  # ceiling: light bounced off the floor
            lt.shade(1, 0, 0),
            lt.shade(-1, 0, 0),
            lt.shade(0, 0, -1),
            lt.shade(0, 0, 1),
        ],
        dtype,
    )
    g.shade[sl] = shades[sid]


def trace(scene: Scene, rays: Rays, with_fields: bool) -> GBuffer:
    """Intersect every ray of ``rays`` with the scene; return the G-buffer ((H, W) arrays)."""
    shape = (rays.ys.size, rays.xs.size)
    dtype = rays.dx.dtype
    g = GBuffer(np.empty(shape, dtype), np.zeros(shape, np.uint8))
    if with_fields:
        g.u, g.v = np.zeros(shape, dtype), np.zeros(shape, dtype)
        g.lod, g.shade = np.zeros(shape, dtype), np.zeros(shape, dtype)
    fx, fy, _, _ = scene.camera.intrinsics
    focal = 0.5 * (fx + fy)
    for r0 in range(0, shape[0], _STRIP):
        _trace_environment(scene, rays, g, focal, slice(r0, min(r0 + _STRIP, shape[0])))
    cam = scene.camera
    for prim in scene.prims:
        pix, zmin = cam.project(prim.corners())
        if pix is None:  # reaches behind the camera: no useful bounding box
            r0, r1, c0, c1 = 0, shape[0], 0, shape[1]
        else:
            r0, r1 = rays.index_range(pix[:, 1].min() - 1, pix[:, 1].max() + 1, 0)
            c0, c1 = rays.index_range(pix[:, 0].min() - 1, pix[:, 0].max() + 1, 1)
        # row strips keep the temporaries of large objects in cache
        for s0 in range(r0, r1, _STRIP):
            box = (slice(s0, min(s0 + _STRIP, r1)), slice(c0, c1))
            # skip strips where everything already drawn is nearer than the whole object
            if c0 < c1 and g.t[box].max() >= zmin:
                _draw(scene, prim, rays, g, box, focal)
    return g


def _draw(scene: Scene, prim: Prim, rays: Rays, g: GBuffer, box: tuple[slice, slice], focal: float):
    """Z-buffer ``prim`` into ``g`` over the rays ``box`` = (rows, cols); write its fields."""
    rs, cs = box
    h = scene.camera.height
    dx, dy, dz = rays.dx[:, cs], rays.dy[rs], rays.dz[rs]
    t, aux = prim.hit(h, dx, dy, dz)
    idx = np.flatnonzero(t < g.t[box])  # winners, flat in the box
    if idx.size == 0:
        return
    # One integer index into the full (contiguous) buffers beats repeated boolean masks.
    bw = t.shape[1]
    ri, ci = np.divmod(idx, bw)
    flat = (ri + rs.start) * g.t.shape[1] + (ci + cs.start)
    tw = t.reshape(-1)[idx]
    g.t.reshape(-1)[flat] = tw
    g.sid.reshape(-1)[flat] = prim.sid
    if g.u is None:
        return
    wdx, wdy, wdz = dx[0, ci], dy[ri, 0], dz[ri, 0]
    px, py, pz = wdx * tw, h + wdy * tw, wdz * tw
    if aux is not None:
        aux = (aux[0].reshape(-1)[idx], aux[1].reshape(-1)[idx], tw)
    u, v, nx, ny, nz = prim.surface(px, py, pz, aux)
    k = _TEX / _EXTENT[_MAT[prim.material]]
    u *= k
    u += prim.offset[0]
    v = v * k + prim.offset[1]
    g.u.reshape(-1)[flat] = _wrap(u)
    g.v.reshape(-1)[flat] = _wrap(v)
    # footprint in texels: distance / (f |cos|) with distance = t |d|, cos = n.d / |d|
    ndot = np.abs(nx * wdx + ny * wdy + nz * wdz)
    n2 = rays.norm2.reshape(-1)[flat]
    g.lod.reshape(-1)[flat] = _lod(tw * n2 * (k / focal) / np.maximum(ndot, 1e-3 * np.sqrt(n2)))
    g.shade.reshape(-1)[flat] = scene.light.shade(nx, ny, nz)


@lru_cache(maxsize=2)
def noise_bank(n: int) -> np.ndarray:
    """Fixed standard-normal float32 samples, reused (at a random offset) by every image."""
    return np.random.default_rng(np.random.SeedSequence(19770707)).standard_normal(
        n + (1 << 16), np.float32
    )


def compose(scene: Scene, rays: Rays, g: GBuffer) -> np.ndarray:
    """Shade the G-buffer into a BGR uint8 image (H, W, 3) (channel order of ``cv2.imwrite``).

    Linear radiance ``J = albedo * texture * shade`` is hazed by Koschmieder's law
    ``I = J t + A (1 - t)``, ``t = exp(-beta d)`` with the Euclidean distance ``d``; the sky is
    the airlight times a gentle elevation gradient. Then gamma 1/2 (``sqrt``), sensor noise and
    rounding to uint8.
    """
    h, w = g.t.shape
    atlas = texture_atlas()
    ex = scene.exposure
    luts = np.zeros((3, 1, 256), np.float32)  # B, G, R albedo per surface id
    yoff = np.zeros((1, 256), np.float32)  # atlas row of the surface's material
    for i, s in enumerate(scene.surfaces):
        luts[:, 0, i] = np.array(s.colour[::-1]) * (ex * 255.0**2)  # sqrt(255^2 I) = 255 sqrt(I)
        yoff[0, i] = _MAT[s.material] * (_TEX + 2 * _PAD) + _PAD - 0.5
    air = [float(a * ex * 255.0**2) for a in scene.airlight[::-1]]
    bank = noise_bank(h * w * 3)
    plane = h * w
    off = scene.noise_offset
    beta = np.float32(-scene.beta)
    sigma = float(scene.noise_sigma * 255.0)
    norm = np.sqrt(rays.norm2)
    # sky: brighter towards the horizon, darker overhead (elevation of the ray)
    elev = rays.dy[:, 0] / np.sqrt(rays.dy[:, 0] ** 2 + rays.dz[:, 0] ** 2)
    sky_gain = (1.04 - 0.18 * np.clip(elev, 0, 1)).astype(np.float32)[:, None]
    c0 = np.float32(2 * _TEX + _PAD - 0.5)
    c1 = np.float32(2 * _TEX + 3 * _PAD - 0.5)
    out = np.empty((h, w, 3), np.uint8)
    for r0 in range(0, h, _STRIP):
        r1 = min(r0 + _STRIP, h)
        sid = g.sid[r0:r1]
        th = np.exp(g.t[r0:r1] * norm[r0:r1] * beta)  # Koschmieder transmission
        # trilinear mip-mapped texture lookup
        lod = g.lod[r0:r1]
        l0 = np.floor(lod)
        frac = lod - l0
        s0 = np.exp2(-l0)
        su = s0 * (g.u[r0:r1] - 2 * _TEX)
        sv = s0 * g.v[r0:r1]
        base = l0 * np.float32(2 * _PAD)
        yb = cv2.LUT(sid, yoff)
        t0 = cv2.remap(atlas, su + (base + c0), sv + yb, cv2.INTER_LINEAR)
        su *= 0.5
        sv *= 0.5
        t1 = cv2.remap(atlas, su + (base + c1), sv + yb, cv2.INTER_LINEAR)
        t1 -= t0
        t1 *= frac
        t1 += t0
        wgt = t1 * g.shade[r0:r1]
        wgt *= th
        q = 1 - th
        np.copyto(q, sky_gain[r0:r1], where=sid == 0)
        chans = []
        for c in range(3):
            lin = cv2.scaleAdd(q, air[c], cv2.multiply(cv2.LUT(sid, luts[c]), wgt))
            n0 = off + c * plane + r0 * w
            noise = bank[n0 : n0 + (r1 - r0) * w].reshape(r1 - r0, w)
            chans.append(cv2.convertScaleAbs(cv2.scaleAdd(noise, sigma, cv2.sqrt(lin))))
        out[r0:r1] = cv2.merge(chans)
    return out


def render_bgr(scene: Scene, grid_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Render ``scene``: BGR uint8 (H, W, 3) image and Position3DGrid float64 (R, C, 4)."""
    cam = scene.camera
    img_rays = make_rays(cam, cam.image_size, "float32")
    g = trace(scene, img_rays, with_fields=True)
    bgr = compose(scene, img_rays, g)
    return bgr, position_grid(scene, grid_shape)


def position_grid(scene: Scene, grid_shape: tuple[int, int]) -> np.ndarray:
    """Make3D ``Position3DGrid`` (R, C, 4) float64: Y (down), X (right), Z, Euclidean d, metres.

    Computed exactly at the rays through the cell centres (float64). Where the Euclidean
    distance exceeds :data:`MAX_DEPTH` (sky, far ground) the point is placed on the ray at
    :data:`NO_RETURN_DEPTH`, the laser's maximum range, which loaders count as valid.
    """
    rays = make_rays(scene.camera, grid_shape, "float64")
    g = trace(scene, rays, with_fields=False)
    norm = np.sqrt(rays.norm2)
    d = g.t * norm
    far = ~(d <= MAX_DEPTH)
    d = np.where(far, NO_RETURN_DEPTH, d)
    z = d / norm
    return np.stack([rays.yn * z, rays.xn * z, z, d], axis=-1).astype(np.float64)
