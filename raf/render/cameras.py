"""Cameras for raf-render: a look-at pinhole, an orbit around a point, keyframed poses and the
INRIA ``cameras.json`` of a 3DGS capture. Every camera is a raf.render.rasterize.Camera
(world-to-camera R, t; x right, y down, z forward, OpenCV's convention, as INRIA's)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from raf.errors import ConfigError
from raf.render.rasterize import Camera


def look_at(eye, target, up=(0.0, 0.0, 1.0), fov_deg: float = 50.0, width: int = 1920, height: int = 1080) -> Camera:
    """A camera at ``eye`` looking at ``target`` with ``up`` towards the top of the image and a
    horizontal field of view ``fov_deg``."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    f = target - eye
    if np.linalg.norm(f) < 1e-12:
        raise ConfigError("camera: eye and target coincide")
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:  # looking along up: any right-hand side will do
        r = np.cross(f, [1.0, 0.0, 0.0] if abs(f[0]) < 0.9 else [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)  # image down
    R = np.stack([r, d, f])
    fx = 0.5 * width / math.tan(math.radians(fov_deg) / 2)
    return Camera(R, -R @ eye, fx, fx, width / 2, height / 2, int(width), int(height))


def orbit(target, radius: float, elevation_deg: float, n: int, fov_deg: float = 50.0, width: int = 1920,
          height: int = 1080, start_deg: float = 0.0, turns: float = 1.0) -> list[Camera]:
    """``n`` cameras on a circle of ``radius`` around ``target`` at ``elevation_deg`` above its
    horizontal plane, ``turns`` times round."""
    target = np.asarray(target, np.float64)
    out = []
    for k in range(n):
        a = math.radians(start_deg) + 2 * math.pi * turns * k / max(n, 1)
        e = math.radians(elevation_deg)
        eye = target + radius * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        out.append(look_at(eye, target, fov_deg=fov_deg, width=width, height=height))
    return out


def inria_cameras(path: Path, width: int | None = None, height: int | None = None) -> list[Camera]:
    """The cameras of an INRIA ``cameras.json`` (each: ``position``, camera-to-world ``rotation``,
    ``fx``, ``fy``, ``width``, ``height``), scaled to ``width`` x ``height`` when given."""
    try:
        items = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cameras {path}: {exc}") from None
    out = []
    for i, c in enumerate(items):
        try:
            rot = np.asarray(c["rotation"], np.float64)  # camera to world
            pos = np.asarray(c["position"], np.float64)
            w0, h0 = int(c["width"]), int(c["height"])
            w, h = width or w0, height or h0
            R = rot.T
            out.append(Camera(R, -R @ pos, float(c["fx"]) * w / w0, float(c["fy"]) * h / h0, w / 2, h / 2, w, h))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"cameras {path}: camera {i}: {exc!r}") from None
    if not out:
        raise ConfigError(f"cameras {path}: no cameras")
    return out


def keyframed(keys: list[dict], times, width: int = 1920, height: int = 1080) -> list[Camera]:
    """A camera per time from keyframes ``{time, eye, target, fov_deg}`` (scene.camera_path):
    eye, target and field of view interpolated linearly in time, held outside the keyframes."""
    if not keys:
        raise ConfigError("scene.camera_path: the scene has no camera keyframes (add some, or use --camera orbit)")
    kt = np.array([float(k["time"]) for k in keys])
    eyes = np.array([k["eye"] for k in keys], np.float64)
    targets = np.array([k["target"] for k in keys], np.float64)
    fovs = np.array([float(k.get("fov_deg", 45.0)) for k in keys])
    at = lambda v, t: np.array([np.interp(t, kt, v[:, j]) for j in range(v.shape[1])])
    return [look_at(at(eyes, t), at(targets, t), fov_deg=float(np.interp(t, kt, fovs)), width=width, height=height)
            for t in times]
