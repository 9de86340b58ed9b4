"""Ray caster for box worlds: one ray per pixel, textured, shaded, with depth and face ids.

Pinhole cameras in the OpenCV convention (x right, y down, z along the optical axis). The
ray of pixel ``(u, v)`` (integer column and row, the pixel's centre) has camera-frame
direction ``((u - c_u) / f_u, (v - c_v) / f_v, 1)``, so the hit distance along it is the
depth ``z`` itself, and a point at camera coordinates ``(x, y, z)`` projects to
``u = c_u + f_u x / z``, ``v = c_v + f_v y / z`` (the inverse of Eq 44-46).

:func:`render_views` renders several cameras of one world in one compiled call (numba,
cached; one thread: rows in parallel halved the time on an idle 2-core machine and
doubled it on a busy one): RGB as float32 in [0, 255], depth in metres (``inf`` where no
surface) and the id ``6 * box + face`` of the surface seen in each pixel (-1 for none).
"""

from __future__ import annotations

import numba
import numpy as np

_EPS = 1e-9


@numba.njit(cache=True, inline="always")
def _sample(atlas, tex, s, t, tiled):
    size = atlas.shape[1]
    if tiled:
        s = s - np.floor(s)
        t = t - np.floor(t)
    else:
        s = min(max(s, 0.0), 1.0)
        t = min(max(t, 0.0), 1.0)
    x = s * (size - 1)
    y = t * (size - 1)
    x0 = int(x)
    y0 = int(y)
    x1 = min(x0 + 1, size - 1)
    y1 = min(y0 + 1, size - 1)
    fx = x - x0
    fy = y - y0
    w00 = (1 - fx) * (1 - fy)
    w01 = fx * (1 - fy)
    w10 = (1 - fx) * fy
    w11 = fx * fy
    return (
        w00 * atlas[tex, y0, x0, 0]
        + w01 * atlas[tex, y0, x1, 0]
        + w10 * atlas[tex, y1, x0, 0]
        + w11 * atlas[tex, y1, x1, 0],
        w00 * atlas[tex, y0, x0, 1]
        + w01 * atlas[tex, y0, x1, 1]
        + w10 * atlas[tex, y1, x0, 1]
        + w11 * atlas[tex, y1, x1, 1],
        w00 * atlas[tex, y0, x0, 2]
        + w01 * atlas[tex, y0, x1, 2]
        + w10 * atlas[tex, y1, x0, 2]
        + w11 * atlas[tex, y1, x1, 2],
    )


@numba.njit(cache=True, inline="always")
def _slab(o, d, h, axis, t_near, t_far, near_face, far_face):
    """One axis of the slab test; ``ok`` False once the ray misses the box."""
    if abs(d) < _EPS:
        return abs(o) <= h, t_near, t_far, near_face, far_face
    t1 = (-h - o) / d
    t2 = (h - o) / d
    if d > 0:
        lo, hi, f_lo, f_hi = t1, t2, 2 * axis, 2 * axis + 1
    else:
        lo, hi, f_lo, f_hi = t2, t1, 2 * axis + 1, 2 * axis
    if lo > t_near:
        t_near = lo
        near_face = f_lo
    if hi < t_far:
        t_far = hi
        far_face = f_hi
    return t_near <= t_far and t_far > 1e-4, t_near, t_far, near_face, far_face


@numba.njit(cache=True, inline="always")
def _ray_direction(rot, fu, fv, cu, cv, u, v):
    """World-frame direction of the ray of pixel ``(u, v)``, of unit length along the axis."""
    dc0 = (u - cu) / fu
    dc1 = (v - cv) / fv
    return (
        rot[0, 0] * dc0 + rot[0, 1] * dc1 + rot[0, 2],
        rot[1, 0] * dc0 + rot[1, 1] * dc1 + rot[1, 2],
        rot[2, 0] * dc0 + rot[2, 1] * dc1 + rot[2, 2],
    )


@numba.njit(cache=True, inline="always")
def _box_hit(origin, d, geom, b):
    """Distance along the ray and face of box ``b`` where the ray meets it (inf, -1: none).

    The slab test runs in the box's yawed frame; a box seen from inside (the room) is hit
    on its far face.
    """
    cy = geom[b, 6]
    sy = geom[b, 7]
    ox = origin[0] - geom[b, 0]
    oy = origin[1] - geom[b, 1]
    t_near = -np.inf
    t_far = np.inf
    near_face = -1
    far_face = -1
    ok, t_near, t_far, near_face, far_face = _slab(
        cy * ox + sy * oy, cy * d[0] + sy * d[1], geom[b, 3], 0, t_near, t_far, near_face, far_face
    )
    if not ok:
        return np.inf, -1
    ok, t_near, t_far, near_face, far_face = _slab(
        -sy * ox + cy * oy,
        -sy * d[0] + cy * d[1],
        geom[b, 4],
        1,
        t_near,
        t_far,
        near_face,
        far_face,
    )
    if not ok:
        return np.inf, -1
    ok, t_near, t_far, near_face, far_face = _slab(
        origin[2] - geom[b, 2], d[2], geom[b, 5], 2, t_near, t_far, near_face, far_face
    )
    if not ok:
        return np.inf, -1
    if geom[b, 9] > 0.5:
        return t_far, far_face
    return t_near, near_face


@numba.njit(cache=True, inline="always")
def _nearest_hit(origin, d, geom):
    """Distance, box and face of the nearest surface along the ray (inf, -1, -1: none)."""
    best_t = np.inf
    best_box = -1
    best_face = -1
    for b in range(geom.shape[0]):
        t, face = _box_hit(origin, d, geom, b)
        if 1e-4 < t < best_t:
            best_t = t
            best_box = b
            best_face = face
    return best_t, best_box, best_face


@numba.njit(cache=True, inline="always")
def _box_point(origin, d, t, geom, b):
    """The point at distance ``t`` along the ray in the frame of box ``b``, metres."""
    cy = geom[b, 6]
    sy = geom[b, 7]
    px = origin[0] + t * d[0] - geom[b, 0]
    py = origin[1] + t * d[1] - geom[b, 1]
    lx = cy * px + sy * py
    ly = -sy * px + cy * py
    lz = origin[2] + t * d[2] - geom[b, 2]
    return lx, ly, lz


@numba.njit(cache=True, inline="always")
def _texture_coords(geom, b, face, lx, ly, lz):
    """Texture coordinates ``(s, t)`` of a point on a face and whether the texture tiles.

    ``(lx, ly, lz)`` is the point in the box frame. Tiled textures repeat every ``tile_m``
    metres; the others stretch once over the face, ``(s, t)`` in [0, 1].
    """
    hx, hy, hz = geom[b, 3], geom[b, 4], geom[b, 5]
    tile = geom[b, 8]
    tiled = tile > 0.0
    axis = face // 2
    positive = face % 2 == 1
    # Texture axes: horizontal as a viewer outside the face sees it, vertical down.
    if axis == 0:
        s_m = (hy - ly) if positive else (ly + hy)
        t_m = lz + hz
        span_s, span_t = 2 * hy, 2 * hz
    elif axis == 1:
        s_m = (lx + hx) if positive else (hx - lx)
        t_m = lz + hz
        span_s, span_t = 2 * hx, 2 * hz
    else:
        s_m = lx + hx
        t_m = ly + hy
        span_s, span_t = 2 * hx, 2 * hy
    if tiled:
        return s_m / tile, t_m / tile, tiled
    return s_m / span_s, t_m / span_t, tiled


@numba.njit(cache=True, inline="always")
def _face_shade(geom, b, face, light):
    """Brightness factor of a face of box ``b``: ambient plus Lambert, times the gain."""
    cy = geom[b, 6]
    sy = geom[b, 7]
    axis = face // 2
    # World-frame normal facing the viewer.
    sign = 1.0 if face % 2 == 1 else -1.0
    if geom[b, 9] > 0.5:
        sign = -sign
    if axis == 0:
        n = (sign * cy, sign * sy, 0.0)
    elif axis == 1:
        n = (-sign * sy, sign * cy, 0.0)
    else:
        n = (0.0, 0.0, sign)
    lambert = -(n[0] * light[0] + n[1] * light[1] + n[2] * light[2])
    return light[4] * (light[3] + (1.0 - light[3]) * max(lambert, 0.0))


@numba.njit(cache=True)
def _render_one(origin, rot, fu, fv, cu, cv, geom, tex, tint, atlas, light, rgb, depth, ids):
    height, width = depth.shape
    for v in range(height):
        for u in range(width):
            d = _ray_direction(rot, fu, fv, cu, cv, u, v)
            t, b, face = _nearest_hit(origin, d, geom)
            if b < 0:
                rgb[v, u, :] = 0.0
                depth[v, u] = np.inf
                ids[v, u] = -1
                continue
            lx, ly, lz = _box_point(origin, d, t, geom, b)
            s, t_tex, tiled = _texture_coords(geom, b, face, lx, ly, lz)
            colour = _sample(atlas, tex[b, face], s, t_tex, tiled)
            shade = _face_shade(geom, b, face, light)
            rgb[v, u, 0] = colour[0] * tint[b, 0] * shade
            rgb[v, u, 1] = colour[1] * tint[b, 1] * shade
            rgb[v, u, 2] = colour[2] * tint[b, 2] * shade
            depth[v, u] = t
            ids[v, u] = 6 * b + face


@numba.njit(cache=True)
def _render_views(origins, rots, fu, fv, cu, cv, geom, tex, tint, atlas, light, rgb, depth, ids):
    for i in range(origins.shape[0]):
        _render_one(
            origins[i],
            rots[i],
            fu,
            fv,
            cu,
            cv,
            geom,
            tex,
            tint,
            atlas,
            light,
            rgb[i],
            depth[i],
            ids[i],
        )


def render_views(
    origins_ned: np.ndarray,
    cam_to_ned: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    size: tuple[int, int],
    world_arrays: tuple[np.ndarray, np.ndarray, np.ndarray],
    atlas: np.ndarray,
    light: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render ``C`` cameras.

    Args:
        origins_ned: ``(C, 3)`` camera centres, NED metres.
        cam_to_ned: ``(C, 3, 3)`` rotations taking camera-frame vectors to NED.
        intrinsics: ``(f_u, f_v, c_u, c_v)`` in pixels.
        size: ``(width, height)`` in pixels.
        world_arrays: :attr:`sim.world.World.arrays`.
        atlas: the texture atlas ``(T, S, S, 3)`` uint8.
        light: :meth:`sim.world.World.light_vector`.

    Returns:
        ``rgb (C, H, W, 3)`` float32 in [0, 255] before clipping, ``depth (C, H, W)``
        float32 metres along each optical axis, ``ids (C, H, W)`` int32.
    """
    width, height = size
    n = origins_ned.shape[0]
    rgb = np.empty((n, height, width, 3), np.float32)
    depth = np.empty((n, height, width), np.float32)
    ids = np.empty((n, height, width), np.int32)
    geom, tex, tint = world_arrays
    fu, fv, cu, cv = (float(x) for x in intrinsics)
    _render_views(
        np.ascontiguousarray(origins_ned, np.float64),
        np.ascontiguousarray(cam_to_ned, np.float64),
        fu,
        fv,
        cu,
        cv,
        geom,
        tex,
        tint,
        atlas,
        np.asarray(light, np.float64),
        rgb,
        depth,
        ids,
    )
    return rgb, depth, ids


@numba.njit(cache=True)
def _finish(rgb, sigma, seed, out):
    # Noise: a sum of four 16-bit uniforms from xorshift64 (Irwin-Hall), unit variance;
    # close to Gaussian and several times cheaper than numpy's normal per pixel.
    state = np.uint64(seed) | np.uint64(1)
    flat_in = rgb.reshape(-1)
    flat_out = out.reshape(-1)
    scale = sigma * np.sqrt(3.0) / 65535.0
    for i in range(flat_in.size):
        value = flat_in[i] + 0.5
        if sigma > 0.0:
            state ^= state << np.uint64(13)
            state ^= state >> np.uint64(7)
            state ^= state << np.uint64(17)
            total = 0.0
            for k in range(4):
                total += float((state >> np.uint64(16 * k)) & np.uint64(0xFFFF))
            value += scale * (total - 2.0 * 65535.0)
        flat_out[i] = 0 if value < 0.0 else (255 if value >= 255.0 else np.uint8(value))


def finish_image(rgb: np.ndarray, noise_sigma: float, seed: int) -> np.ndarray:
    """Sensor output: white noise of ``noise_sigma`` grey levels, rounded, clipped to uint8."""
    out = np.empty(rgb.shape, np.uint8)
    _finish(np.ascontiguousarray(rgb, np.float32), float(noise_sigma), int(seed), out)
    return out
