"""3D Gaussian splatting rasteriser in Warp (the standard 3DGS forward pass, Kerbl et al. 2023).

For a pinhole camera x_c = R x + t with focal lengths (fx, fy) and principal point (cx, cy):
  EWA projection   Sigma_2D = J R Sigma R^T J^T + 0.3 I,   J = [[fx/z, 0, -fx x/z^2], [0, fy/z, -fy y/z^2]]
                   (the 0.3 px^2 low-pass of the reference implementation; J at x/z and y/z
                   clamped to the image's extent plus 0.3 of its half-width, as there), its
                   inverse the conic,
                   and a footprint of radius ceil(3 sqrt(lambda_max)) pixels
  colour           SH up to degree 3 in the direction from the camera centre to the mean, + 0.5,
                   clamped at 0 (raf/recoupling/sh.py, on the host in float64)
  binning          16 x 16 pixel tiles; each Gaussian is listed in every tile its footprint
                   touches, in depth order (a sort by depth, then a stable sort by tile)
  compositing      per pixel, front to back over its tile's list:
                   alpha = min(0.99, o exp(-1/2 d^T conic d)) (skipped below 1/255),
                   C += T alpha c,  T *= 1 - alpha, stopping once T would fall below 1e-4;
                   then C += T background
Pixel (i, j) is sampled at its centre (i + 0.5, j + 0.5). Gaussians closer than 0.01 m to the
camera plane are culled, as the reference does at z < 0.2 of its scene units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from raf.assets.gaussians import GaussianData
from raf.recoupling.sh import eval_sh

wp.set_module_options({"enable_backward": False})

TILE = wp.constant(16)
NEAR = wp.constant(0.01)  # m: Gaussians nearer the camera plane than this are not drawn


@dataclass
class Camera:
    """A pinhole camera: world-to-camera rotation ``R`` (3x3, rows the camera's x right, y down,
    z forward axes) and translation ``t``, focal lengths and principal point in pixels."""

    R: np.ndarray
    t: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def centre(self) -> np.ndarray:
        return -np.asarray(self.R, np.float64).T @ np.asarray(self.t, np.float64)


@wp.kernel
def _project(means: wp.array(dtype=wp.vec3), cov3: wp.array(dtype=wp.mat33), R: wp.mat33, t: wp.vec3, fx: float,
             fy: float, cx: float, cy: float, width: float, height: float, tiles_x: int, tiles_y: int,
             mean2d: wp.array(dtype=wp.vec2), conic: wp.array(dtype=wp.vec3), depth: wp.array(dtype=float),
             rect: wp.array(dtype=wp.vec4i), touched: wp.array(dtype=int)):
    i = wp.tid()
    p = R * means[i] + t
    touched[i] = 0
    depth[i] = 1.0e30
    if p[2] < NEAR:
        return
    z = p[2]
    # the Jacobian is taken at the mean pulled back to 1.3 x the field of view, so a Gaussian far
    # off screen does not smear across it
    mx = 0.15 * width / fx
    my = 0.15 * height / fy
    jx = z * wp.clamp(p[0] / z, -cx / fx - mx, (width - cx) / fx + mx)
    jy = z * wp.clamp(p[1] / z, -cy / fy - my, (height - cy) / fy + my)
    j = wp.mat33(fx / z, 0.0, -fx * jx / (z * z), 0.0, fy / z, -fy * jy / (z * z), 0.0, 0.0, 0.0)
    c = j * (R * cov3[i] * wp.transpose(R)) * wp.transpose(j)
    a = c[0, 0] + 0.3
    b = c[0, 1]
    d = c[1, 1] + 0.3
    det = a * d - b * b
    if det <= 0.0:
        return
    mid = 0.5 * (a + d)
    lam = mid + wp.sqrt(wp.max(0.1, mid * mid - det))
    r = wp.ceil(3.0 * wp.sqrt(lam))
    u = fx * p[0] / z + cx
    v = fy * p[1] / z + cy
    x0 = wp.max(int(wp.floor((u - r) / float(TILE))), 0)
    x1 = wp.min(int(wp.floor((u + r) / float(TILE))) + 1, tiles_x)
    y0 = wp.max(int(wp.floor((v - r) / float(TILE))), 0)
    y1 = wp.min(int(wp.floor((v + r) / float(TILE))) + 1, tiles_y)
    if x1 <= x0 or y1 <= y0:
        return
    mean2d[i] = wp.vec2(u, v)
    conic[i] = wp.vec3(d / det, -b / det, a / det)
    depth[i] = z
    rect[i] = wp.vec4i(x0, y0, x1, y1)
    touched[i] = (x1 - x0) * (y1 - y0)


@wp.kernel
def _gather_counts(order: wp.array(dtype=int), touched: wp.array(dtype=int), counts: wp.array(dtype=int)):
    k = wp.tid()
    counts[k] = touched[order[k]]


@wp.kernel
def _emit(order: wp.array(dtype=int), rect: wp.array(dtype=wp.vec4i), touched: wp.array(dtype=int),
          offsets: wp.array(dtype=int), tiles_x: int, keys: wp.array(dtype=int), values: wp.array(dtype=int)):
    k = wp.tid()  # in depth order, so each tile's list comes out front to back after a stable sort
    g = order[k]
    if touched[g] == 0:
        return
    o = offsets[k] - touched[g]  # the scan is inclusive
    r = rect[g]
    for ty in range(r[1], r[3]):
        for tx in range(r[0], r[2]):
            keys[o] = ty * tiles_x + tx
            values[o] = g
            o += 1


@wp.kernel
def _ranges(keys: wp.array(dtype=int), n: int, start: wp.array(dtype=int), end: wp.array(dtype=int)):
    k = wp.tid()
    tile = keys[k]
    if k == 0 or keys[k - 1] != tile:
        start[tile] = k
    if k == n - 1 or keys[k + 1] != tile:
        end[tile] = k + 1


@wp.kernel
def _composite(values: wp.array(dtype=int), start: wp.array(dtype=int), end: wp.array(dtype=int),
               mean2d: wp.array(dtype=wp.vec2), conic: wp.array(dtype=wp.vec3), opacity: wp.array(dtype=float),
               colour: wp.array(dtype=wp.vec3), background: wp.vec3, tiles_x: int,
               image: wp.array2d(dtype=wp.vec3)):
    py, px = wp.tid()
    tile = (py // TILE) * tiles_x + px // TILE
    x = float(px) + 0.5
    y = float(py) + 0.5
    T = float(1.0)
    c = wp.vec3(0.0)
    for k in range(start[tile], end[tile]):
        g = values[k]
        dx = x - mean2d[g][0]
        dy = y - mean2d[g][1]
        q = conic[g]
        power = -0.5 * (q[0] * dx * dx + q[2] * dy * dy) - q[1] * dx * dy
        if power > 0.0:
            continue
        alpha = wp.min(0.99, opacity[g] * wp.exp(power))
        if alpha < 1.0 / 255.0:
            continue
        t_next = T * (1.0 - alpha)
        if t_next < 1.0e-4:
            break
        c = c + (alpha * T) * colour[g]
        T = t_next
    image[py, px] = c + T * background


def colours(g: GaussianData, centre: np.ndarray) -> np.ndarray:
    """Each Gaussian's colour seen from ``centre``: SH in the view direction, + 0.5, clamped at 0."""
    d = g.means.astype(np.float64) - np.asarray(centre, np.float64)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.maximum(eval_sh(g.sh_dc, g.sh_rest, d) + 0.5, 0.0)


def _uploaded(g: GaussianData, cam: Camera, device: str):
    """``g`` on the device and projected for ``cam``: (opacity, colour, mean2d, conic, depth, rect,
    touched) with depth 1e30 and touched 0 for a Gaussian that is not drawn."""
    n = len(g)
    tiles_x, tiles_y = (int(cam.width) + TILE - 1) // TILE, (int(cam.height) + TILE - 1) // TILE
    f32 = lambda a: np.ascontiguousarray(a, np.float32)
    means = wp.array(f32(g.means), dtype=wp.vec3, device=device)
    cov3 = wp.array(f32(g.covariances()), dtype=wp.mat33, device=device)
    opacity = wp.array(f32(1.0 / (1.0 + np.exp(-g.opacity_logit.astype(np.float64)))), dtype=float, device=device)
    colour = wp.array(f32(colours(g, cam.centre)), dtype=wp.vec3, device=device)
    mean2d = wp.zeros(n, dtype=wp.vec2, device=device)
    conic = wp.zeros(n, dtype=wp.vec3, device=device)
    depth = wp.zeros(2 * n, dtype=float, device=device)  # radix sorts take twice the count
    rect = wp.zeros(n, dtype=wp.vec4i, device=device)
    touched = wp.zeros(n, dtype=int, device=device)
    wp.launch(_project, dim=n, inputs=[means, cov3, wp.mat33(*f32(cam.R).ravel()), wp.vec3(*f32(cam.t)),
                                       float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy), float(cam.width),
                                       float(cam.height), tiles_x, tiles_y, mean2d, conic, depth, rect, touched],
              device=device)
    return opacity, colour, mean2d, conic, depth, rect, touched


def project(g: GaussianData, cam: Camera, device: str = "cpu") -> dict[str, np.ndarray]:
    """The projection step alone, on the host: each Gaussian's pixel centre ``mean2d`` (n, 2),
    ``conic`` (n, 3: the inverse 2D covariance's xx, xy, yy), camera ``depth`` (n,) and whether it
    is ``drawn`` (in front of the near plane and touching the image's tiles)."""
    if len(g) == 0:
        return {"mean2d": np.zeros((0, 2)), "conic": np.zeros((0, 3)), "depth": np.zeros(0), "drawn": np.zeros(0, bool)}
    _, _, mean2d, conic, depth, _, touched = _uploaded(g, cam, device)
    return {"mean2d": mean2d.numpy(), "conic": conic.numpy(), "depth": depth.numpy()[: len(g)],
            "drawn": touched.numpy() > 0}


def render(g: GaussianData, cam: Camera, background=(0.0, 0.0, 0.0), device: str = "cpu") -> np.ndarray:
    """The image (height, width, 3) of ``g`` seen by ``cam``, linear RGB in [0, 1] where the
    Gaussians' colours are."""
    n, w, h = len(g), int(cam.width), int(cam.height)
    tiles_x, tiles_y = (w + TILE - 1) // TILE, (h + TILE - 1) // TILE
    image = wp.zeros((h, w), dtype=wp.vec3, device=device)
    bg = wp.vec3(*np.asarray(background, np.float32))
    if n == 0:
        image.fill_(bg)
        return image.numpy()
    opacity, colour, mean2d, conic, depth, rect, touched = _uploaded(g, cam, device)
    order = wp.array(np.concatenate([np.arange(n, dtype=np.int32), np.zeros(n, np.int32)]), dtype=int, device=device)
    wp.utils.radix_sort_pairs(depth, order, n)
    counts = wp.zeros(n, dtype=int, device=device)
    wp.launch(_gather_counts, dim=n, inputs=[order, touched, counts], device=device)
    offsets = wp.zeros(n, dtype=int, device=device)
    wp.utils.array_scan(counts, offsets, inclusive=True)
    total = int(offsets.numpy()[-1])
    start = wp.zeros(tiles_x * tiles_y, dtype=int, device=device)
    end = wp.zeros(tiles_x * tiles_y, dtype=int, device=device)
    if total:
        keys = wp.zeros(2 * total, dtype=int, device=device)
        values = wp.zeros(2 * total, dtype=int, device=device)
        wp.launch(_emit, dim=n, inputs=[order, rect, touched, offsets, tiles_x, keys, values], device=device)
        wp.utils.radix_sort_pairs(keys, values, total)
        wp.launch(_ranges, dim=total, inputs=[keys, total, start, end], device=device)
    else:
        values = wp.zeros(1, dtype=int, device=device)
    wp.launch(_composite, dim=(h, w), inputs=[values, start, end, mean2d, conic, opacity, colour, bg, tiles_x, image],
              device=device)
    return image.numpy()
