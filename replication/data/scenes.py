"""Scene geometry, procedural textures and the vectorised renderer behind the synthetic set.

World frame: X right, Y up, Z forward (horizontal), metres, ground plane ``Y = 0``. The camera
sits at ``(0, h, 0)``, pitched about X by ``pitch`` (radians, positive looks up), no roll. Camera
frame: X right, Y down (image rows), Z along the optical axis. Ray directions are scaled so that
their camera-frame Z component is 1; the ray parameter of a hit is then the projective depth Z.

Because the camera has no roll, a pixel ray's world X component depends only on its column and its
world Y and Z components only on its row. Every intersection below is written with (1, W) column
vectors and (H, 1) row vectors, so NumPy broadcasts them into (H, W) only where needed.

Rendering is deferred: every primitive is intersected inside its projected bounding box
(z-buffered, near to far, in row strips), writing per pixel only the ray parameter and a surface
id. A second pass, in the same row strips (which stay in cache), evaluates once per visible pixel
the texture coordinates, mip level and Lambertian shading of its surface, looks the textures up
(trilinear, from a mip-mapped atlas whose texels are fixed in world units, so far textures average
out instead of aliasing), applies Koschmieder's law with the Euclidean distance, adds sensor noise
and quantises. Everything per pixel is float32 (the depth grid is traced in float64).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import lru_cache

import cv2
import numpy as np

GENERATOR_VERSION = "3"  # 2: sky/far ground at 81.9 m; 3: float32 shading, deferred surface pass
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
    norm: np.ndarray  # |d| (H, W)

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
    return xs, ys, xn, yn, norm2, np.log2(norm2), np.sqrt(norm2)


def make_rays(cam: Camera, shape: tuple[int, int], dtype: str = "float32") -> Rays:
    """Rays through the centres of a ``shape`` = (rows, cols) grid of cells covering the image.

    With ``shape == cam.image_size`` these are the pixel centres (pixel j at x = j).
    """
    h, w = cam.image_size
    r, c = shape
    # Cell centres in pixel coordinates: ((i + 0.5) * H / R - 0.5).
    xs_key = (0.5 * w / c - 0.5, (c - 0.5) * w / c - 0.5, c)
    ys_key = (0.5 * h / r - 0.5, (r - 0.5) * h / r - 0.5, r)
    xs, ys, xn, yn, norm2, log2_norm2, norm = _normalised(xs_key, ys_key, cam.intrinsics, dtype)
    s, co = math.sin(cam.pitch), math.cos(cam.pitch)
    dy = (s - co * yn).astype(dtype)
    dz = (co + s * yn).astype(dtype)
    return Rays(xs, ys, xn, yn, xn, dy, dz, norm2, log2_norm2, norm)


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
        disc = b * b
        disc -= a * c
        ok = disc >= 0
        np.sqrt(disc, out=disc, where=ok)
        disc += b
        t = np.negative(disc, out=disc)
        t /= a
        y = t * dy
        ok &= y >= self.y0 - h
        ok &= y <= self.y1 - h
        ok &= t > 0
        np.copyto(t, _INF, where=~ok)
        return t

    def surface(self, px, py, pz):
        nx = (px - self.cx) * (1 / self.r)
        nz = (pz - self.cz) * (1 / self.r)
        u = np.arctan2(nz, nx)
        u *= self.r
        return u, py, nx, 0.0, nz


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

    def screen_bounds(self, cam: Camera) -> tuple[float, float, float, float] | None:
        """Exact pixel extent (x0, x1, y0, y1) of the silhouette, or None (camera too close).

        The image lines x = const (y = const) are the planes through the camera containing its
        Y (X) axis; the bounds are the two such planes tangent to the ellipsoid, where
        ``(n . (c - C))**2 = sum(n_i**2 r_i**2)``: a quadratic in ``cx - x`` (``cy - y``).
        """
        fx, fy, pcx, pcy = cam.intrinsics
        s, c = math.sin(cam.pitch), math.cos(cam.pitch)
        ey = self.cy - cam.height
        zc = s * ey + c * self.cz  # camera-frame depth of the centre
        yc = -c * ey + s * self.cz
        rx2, ry2, rz2 = self.rx**2, self.ry**2, self.rz**2
        a = zc * zc - (s * s * ry2 + c * c * rz2)
        if zc <= 0 or a <= 1e-9 * zc * zc:
            return None
        out = []
        for half_b, cc, centre in (
            (zc * fx * self.cx, (fx * self.cx) ** 2 - fx * fx * rx2, pcx),
            (
                zc * fy * yc - fy * s * c * (rz2 - ry2),
                (fy * yc) ** 2 - fy * fy * (c * c * ry2 + s * s * rz2),
                pcy,
            ),
        ):
            disc = half_b * half_b - a * cc
            if disc < 0:
                return None
            r = math.sqrt(disc)
            w0, w1 = (-half_b - r) / a, (-half_b + r) / a
            out += [centre - w1, centre - w0]
        return out[0], out[1], out[2], out[3]

    def hit(self, h, dx, dy, dz):
        ox, oy, oz = -self.cx / self.rx, (h - self.cy) / self.ry, -self.cz / self.rz
        ex, ey, ez = dx / self.rx, dy / self.ry, dz / self.rz
        a = ex * ex + (ey * ey + ez * ez)
        b = ox * ex + (oy * ey + oz * ez)
        c = ox * ox + oy * oy + oz * oz - 1.0
        disc = b * b
        disc -= a * c
        ok = disc >= 0
        np.sqrt(disc, out=disc, where=ok)
        disc += b
        t = np.negative(disc, out=disc)
        t /= a
        ok &= t > 0
        ok &= t * dy >= -h
        np.copyto(t, _INF, where=~ok)
        return t

    def surface(self, px, py, pz):
        qx, qy, qz = (px - self.cx) / self.rx, (py - self.cy) / self.ry, (pz - self.cz) / self.rz
        nx, ny, nz = qx * (1 / self.rx), qy * (1 / self.ry), qz * (1 / self.rz)
        inv = nx * nx + ny * ny
        inv += nz * nz
        np.sqrt(inv, out=inv)
        np.reciprocal(inv, out=inv)
        u = np.arctan2(qz, qx)
        u *= 0.5 * (self.rx + self.rz)
        nx *= inv
        ny *= inv
        nz *= inv
        return u, py, nx, ny, nz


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
            ix = dx * c - dz * s
            np.reciprocal(ix, out=ix)
            iz = dx * s + dz * c
            np.reciprocal(iz, out=iz)
            iy = 1 / dy  # (rows, 1)
            ax, bx = (-self.hx - ox) * ix, (self.hx - ox) * ix
            az, bz = (-self.hz - oz) * iz, (self.hz - oz) * iz
            ay, by = (self.y0 - h) * iy, (self.y1 - h) * iy
            tn = np.minimum(ax, bx)
            tf = np.maximum(ax, bx, out=ax)
            np.maximum(tn, np.minimum(az, bz, out=ix), out=tn)
            np.minimum(tf, np.maximum(az, bz, out=iz), out=tf)
            np.maximum(tn, np.minimum(ay, by), out=tn)
            np.minimum(tf, np.maximum(ay, by), out=tf)
            ok = tf >= tn
            ok &= tn > 0
        np.copyto(tn, _INF, where=~ok)
        return tn

    def surface(self, px, py, pz):
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        qx, qz = px - self.cx, pz - self.cz
        lx = qx * c - qz * s
        lz = qx * s + qz * c
        # the face hit is the one the point lies on: least distance to a bounding plane
        ex = self.hx - np.abs(lx)
        ez = self.hz - np.abs(lz)
        mid, half = 0.5 * (self.y0 + self.y1), 0.5 * (self.y1 - self.y0)
        ey = half - np.abs(py - mid)
        fx = ex <= np.minimum(ez, ey)
        fz = ~fx & (ez <= ey)
        fy = ~(fx | fz)
        one = px.dtype.type(1)
        # Local face normals (x', y, z') -> world (x, z): x' axis (c, -s), z' axis (s, c).
        nlx = np.copysign(one, lx) * fx
        nlz = np.copysign(one, lz) * fz
        ny = np.copysign(one, py - mid) * fy
        nx = nlx * c + nlz * s
        nz = nlz * c - nlx * s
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
        prim.offset = tuple(float(o) for o in self.rng.uniform(0, _TEX, 2))
        prim.sid = self.surface(prim.material, prim.colour)
        for f in fields(prim):  # Python floats: NumPy scalars would promote float32 to float64
            if isinstance(getattr(prim, f.name), np.floating):
                setattr(prim, f.name, float(getattr(prim, f.name)))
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
        ground_offset=tuple(float(o) for o in rng.uniform(0, _TEX, 2)),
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
    """Per-ray results of tracing: (H, W) arrays, plus where each primitive won pixels."""

    t: np.ndarray  # projective depth Z of the hit, m (inf: nothing hit)
    sid: np.ndarray  # uint8 surface id (0: sky)
    # per row strip of _STRIP rows: (prim, rows, cols) windows in which ``prim`` won pixels
    strips: list[list[tuple[Prim, slice, slice]]] = field(default_factory=list)


def _wrap(x: np.ndarray) -> np.ndarray:
    """``x mod S`` in place (float; ``np.mod`` is several times slower)."""
    f = x * (1.0 / _TEX)
    np.floor(f, out=f)
    f *= _TEX
    x -= f
    return x


def _lod(texels_per_pixel: np.ndarray) -> np.ndarray:
    """Mip level of a footprint (in place)."""
    x = np.maximum(texels_per_pixel, 1.0, out=texels_per_pixel)
    np.log2(x, out=x)
    return np.clip(x, 0.0, _LOD_MAX, out=x)


def _environment(scene: Scene, rays: Rays, sl: slice, focal: float | None = None):
    """Ground plane (outdoor) or room (indoor) for the rows ``sl``: every ray hits or is sky.

    Returns ``t`` ((rows, 1) or (rows, W)), ``sid`` (rows, W) uint8 and, when ``focal`` is
    given, the fields ``(u, v, lod, shade)`` (rows, W) (zero on the sky), else None. Dense but
    separable: ``dx`` is per column, ``dy``/``dz`` per row.
    """
    h = scene.camera.height
    dx, dy, dz = rays.dx, rays.dy[sl], rays.dz[sl]
    dtype = dx.dtype
    shape = (dy.shape[0], dx.shape[1])
    k = _TEX / _GROUND_EXTENT
    if scene.room is None:
        with np.errstate(divide="ignore"):
            t = np.where(dy < 0, -h / dy, np.inf).astype(dtype)  # (rows, 1)
        sid = np.zeros(shape, np.uint8)
        below = dy[:, 0] < 0
        g0 = int(np.argmax(below)) if below.any() else shape[0]  # ground rows at the bottom
        fields = None
        if focal is not None:
            fields = tuple(np.empty(shape, dtype) for _ in range(4))
            for f in fields:
                f[:g0] = 0
        if g0 == shape[0]:
            return t, sid, fields
        tg, dzg = t[g0:], dz[g0:]
        c, s = math.cos(scene.road_yaw), math.sin(scene.road_yaw)
        # ground point (x, z) = (dx t, dz t); texel coordinates across / along the road
        across = (dx * (c * k)) * tg
        across -= (dzg * tg) * (s * k)
        if fields is not None:
            return t, sid, _ground_fields(scene, rays, sl, g0, tg, across, focal, fields)
        dist = np.abs(across - scene.road_centre * k)
        walk = dist < (scene.road_half + scene.walk_width) * k
        road = dist < scene.road_half * k
        sg = sid[g0:]
        np.add(walk.view(np.uint8), road.view(np.uint8), out=sg)
        sg += np.uint8(1)  # 1 lawn, 2 walk, 3 road
        return t, sid, None

    xl, xr, ceil, depth = scene.room
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, xr / dx, xl / dx)  # (1, W)
        ty = np.where(dy > 0, (ceil - h) / dy, -h / dy)  # (rows, 1)
        tz = np.where(dz > 0, depth / dz, -0.5 / dz)
    tx = np.where(np.isfinite(tx) & (tx > 0), tx, np.inf).astype(dtype)
    fc = ty < tz  # (rows, 1) floor or ceiling (else back or front wall) unless a side wall
    tyz = np.minimum(ty, tz).astype(dtype)
    side = tx < tyz  # (rows, W) a side wall is nearer than floor/ceiling/back
    t = np.minimum(tx, tyz)
    sid_x = np.where(dx > 0, 4, 3).astype(np.uint8)
    sid_yz = np.where(fc, np.where(dy > 0, 2, 1), np.where(dz > 0, 5, 6)).astype(np.uint8)
    sid = np.where(side, sid_x, sid_yz)
    if focal is None:
        return t, sid, None
    # Separable: on a side wall everything depends on the column (t = tx), elsewhere on the
    # row (t = tyz), except the texel coordinate running across the image.
    u = np.where(side, dz * tx, dx * tyz)
    u *= k
    u += scene.ground_offset[0]
    v_row = np.where(fc, dz * tyz, h + dy * tyz)
    v = np.where(side, h + dy * tx, v_row)
    v *= k
    v += scene.ground_offset[1]
    u, v = _wrap(u), _wrap(v)
    # footprint in texels t |d|^2 k / (f |n . d|): side walls |dx|, floor/ceiling |dy|,
    # back/front |dz|; in log2, per column or per row plus log2 |d|^2
    with np.errstate(divide="ignore"):
        l_col = np.log2(tx * (k / focal) / np.maximum(np.abs(dx), 1e-3)).astype(dtype)
        n_row = np.where(fc, np.abs(dy), np.abs(dz))
        l_row = np.log2(tyz * (k / focal) / np.maximum(n_row, 1e-3)).astype(dtype)
    lod = np.where(side, l_col, l_row)
    lod += rays.log2_norm2[sl]
    np.clip(lod, 0.0, _LOD_MAX, out=lod)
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
    shade = np.where(side, shades[sid_x], shades[sid_yz])
    return t, sid, (u, v, lod, shade)


def _ground_fields(scene, rays, sl, g0, t, across, focal, fields):
    """Fill ``fields`` (u, v, lod, shade) for the ground rows ``g0:`` of the strip ``sl``."""
    h = scene.camera.height
    k = _TEX / _GROUND_EXTENT
    dx, dy, dz = rays.dx, rays.dy[sl][g0:], rays.dz[sl][g0:]
    c, s = math.cos(scene.road_yaw), math.sin(scene.road_yaw)
    u, v, lod, shade = fields
    across += scene.ground_offset[0]
    u[g0:] = _wrap(across)
    along = (dx * (s * k)) * t
    along += (dz * t) * (c * k) + scene.ground_offset[1]
    v[g0:] = _wrap(along)
    # footprint on the ground: Euclidean distance / (f cos) = norm2 * h / (f dy^2)
    np.add(
        rays.log2_norm2[sl][g0:],
        np.log2(h * k / focal / (dy * dy)).astype(dx.dtype),
        out=lod[g0:],
    )
    np.clip(lod[g0:], 0.0, _LOD_MAX, out=lod[g0:])
    shade[g0:] = scene.light.shade(0.0, 1.0, 0.0)
    return fields


def trace(scene: Scene, rays: Rays, with_fields: bool) -> GBuffer:
    """Intersect every ray of ``rays`` with the scene; return the G-buffer ((H, W) arrays).

    Visibility only (depth and surface id); with ``with_fields`` the windows where each
    primitive won pixels are kept for :func:`surface_fields`.
    """
    shape = (rays.ys.size, rays.xs.size)
    dtype = rays.dx.dtype
    g = GBuffer(np.empty(shape, dtype), np.zeros(shape, np.uint8))
    g.strips = [[] for _ in range(0, shape[0], _STRIP)]
    for r0 in range(0, shape[0], _STRIP):
        sl = slice(r0, min(r0 + _STRIP, shape[0]))
        t, sid, _ = _environment(scene, rays, sl)
        g.t[sl] = t
        g.sid[sl] = sid
    cam = scene.camera
    h = cam.height
    for prim in scene.prims:
        pix, zmin = cam.project(prim.corners())
        if pix is None:  # reaches behind the camera: no useful bounding box
            r0, r1, c0, c1 = 0, shape[0], 0, shape[1]
        else:
            x0, x1 = pix[:, 0].min(), pix[:, 0].max()
            y0, y1 = pix[:, 1].min(), pix[:, 1].max()
            exact = prim.screen_bounds(cam) if isinstance(prim, Ellipsoid) else None
            if exact is not None:  # tighter than the projected bounding box corners
                x0, x1 = max(x0, exact[0]), min(x1, exact[1])
                y0, y1 = max(y0, exact[2]), min(y1, exact[3])
            r0, r1 = rays.index_range(y0 - 1, y1 + 1, 0)
            c0, c1 = rays.index_range(x0 - 1, x1 + 1, 1)
        if r0 >= r1 or c0 >= c1:
            continue
        cs = slice(c0, c1)
        dx = rays.dx[:, cs]
        sid = np.uint8(prim.sid)
        # row strips (aligned with the compose strips) keep the temporaries in cache
        for s0 in range(r0 - r0 % _STRIP, r1, _STRIP):
            rs = slice(max(s0, r0), min(s0 + _STRIP, r1))
            gt = g.t[rs, cs]
            # skip strips where everything already drawn is nearer than the whole object
            if gt.max() < zmin:
                continue
            t = prim.hit(h, dx, rays.dy[rs], rays.dz[rs])
            win = t < gt
            cols = np.flatnonzero(win.any(axis=0))
            if cols.size == 0:
                continue
            np.copyto(gt, t, where=win)
            np.copyto(g.sid[rs, cs], sid, where=win)
            if with_fields:
                rows = np.flatnonzero(win.any(axis=1))
                g.strips[s0 // _STRIP].append(
                    (
                        prim,
                        slice(rs.start + int(rows[0]), rs.start + int(rows[-1]) + 1),
                        slice(c0 + int(cols[0]), c0 + int(cols[-1]) + 1),
                    )
                )
    return g


def surface_fields(scene: Scene, rays: Rays, g: GBuffer, r0: int, focal: float):
    """Texel coordinates, mip level and shading of the visible surfaces in one row strip.

    Returns ``(u, v, lod, shade)``, each (rows, W) for rows ``r0 : r0 + _STRIP``.
    """
    r1 = min(r0 + _STRIP, g.t.shape[0])
    _, _, (u, v, lod, shade) = _environment(scene, rays, slice(r0, r1), focal)
    h = scene.camera.height
    light = scene.light
    for prim, rs, cs in g.strips[r0 // _STRIP]:
        mask = g.sid[rs, cs] == prim.sid
        if not mask.any():  # overwritten by a nearer primitive
            continue
        tw = g.t[rs, cs]  # other surfaces' depth (or inf) off the mask: masked out below
        dx, dy, dz = rays.dx[:, cs], rays.dy[rs], rays.dz[rs]
        k = float(_TEX / _EXTENT[_MAT[prim.material]])
        with np.errstate(invalid="ignore", over="ignore"):
            py = dy * tw
            py += h
            pu, pv, nx, ny, nz = prim.surface(dx * tw, py, dz * tw)
            pu *= k
            pu += prim.offset[0]
            pv = pv * k
            pv += prim.offset[1]
            # footprint in texels: distance / (f |cos|), distance = t |d|, cos = n.d / |d|
            ndot = nx * dx
            ndot += ny * dy
            ndot += nz * dz
            np.abs(ndot, out=ndot)
            n2 = rays.norm2[rs, cs]
            np.maximum(ndot, 1e-3 * np.sqrt(n2), out=ndot)
            tex = tw * n2
            tex *= k / focal
            tex /= ndot
            loc = (slice(rs.start - r0, rs.stop - r0), cs)
            _put(u[loc], _wrap(pu), mask)
            _put(v[loc], _wrap(pv), mask)
            _put(lod[loc], _lod(tex), mask)
            _put(shade[loc], light.shade(nx, ny, nz), mask)
    return u, v, lod, shade


def _put(dst: np.ndarray, src: np.ndarray, mask: np.ndarray) -> None:
    """``dst[mask] = src[mask]`` in place (``cv2.copyTo`` writes into strided views in place
    and is several times faster than ``np.copyto(where=)``; it needs matching arrays)."""
    if src.dtype == dst.dtype and src.shape == dst.shape:
        cv2.copyTo(src, mask.view(np.uint8), dst)
    else:
        np.copyto(dst, src, where=mask)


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
    norm = rays.norm
    # sky: brighter towards the horizon, darker overhead (elevation of the ray)
    elev = rays.dy[:, 0] / np.sqrt(rays.dy[:, 0] ** 2 + rays.dz[:, 0] ** 2)
    sky_gain = (1.04 - 0.18 * np.clip(elev, 0, 1)).astype(np.float32)[:, None]
    c0 = np.float32(2 * _TEX + _PAD - 0.5)
    c1 = np.float32(2 * _TEX + 3 * _PAD - 0.5)
    fx, fy, _, _ = scene.camera.intrinsics
    focal = 0.5 * (fx + fy)
    out = np.empty((h, w, 3), np.uint8)
    for r0 in range(0, h, _STRIP):
        r1 = min(r0 + _STRIP, h)
        u, v, lod, shade = surface_fields(scene, rays, g, r0, focal)
        sid = g.sid[r0:r1]
        th = np.exp(g.t[r0:r1] * norm[r0:r1] * beta)  # Koschmieder transmission
        # trilinear mip-mapped texture lookup
        l0 = np.floor(lod)
        frac = lod - l0
        s0 = np.exp2(-l0)
        u -= 2 * _TEX
        su = u * s0
        sv = v * s0
        base = l0 * np.float32(2 * _PAD)
        yb = cv2.LUT(sid, yoff)
        t0 = cv2.remap(atlas, su + (base + c0), sv + yb, cv2.INTER_LINEAR)
        su *= 0.5
        sv *= 0.5
        t1 = cv2.remap(atlas, su + (base + c1), sv + yb, cv2.INTER_LINEAR)
        t1 -= t0
        t1 *= frac
        t1 += t0
        wgt = t1 * shade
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
    norm = rays.norm
    d = g.t * norm
    far = ~(d <= MAX_DEPTH)
    d = np.where(far, NO_RETURN_DEPTH, d)
    z = d / norm
    return np.stack([rays.yn * z, rays.xn * z, z, d], axis=-1).astype(np.float64)
