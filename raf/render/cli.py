"""``raf-render``: a run's recoupled Gaussians as images and a video.

    raf-render outputs/gs_drop/<run> --out renders/gs_drop              # an orbit, 1280 x 720
    raf-render <run> --camera capture/cameras.json --camera-index 3     # a capture's own camera
    raf-render <run> --camera fixed --elevation 20 --azimuth 45         # one camera for every frame
    raf-render <run> --camera scene                                     # the scene's camera_path keyframes
    raf-render multirun/gs_drop/<time>/* --out renders/ablations        # the runs side by side

Each frame draws every dynamic asset's Gaussians of that frame (``frames/<asset>_NNNNN.ply``)
and the static captures the scene renders (``static/<name>.ply``), with the standard 3DGS
rasteriser (raf/render/rasterize.py, Warp: the same code on the CPU and on CUDA). It writes
``frame_NNNNN.png`` for every frame and ``video.mp4`` at the run's frame rate. With several runs
(an ablation sweep), each image holds them side by side, left to right in the order given, seen
from the same camera. Assets without Gaussians (fluids, meshes) are not drawn.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from raf.errors import RafError

_FRAME = re.compile(r"^(.+)_(\d{5,})\.ply$")


class RenderError(RafError):
    pass


def frame_files(run: Path) -> dict[int, list[Path]]:
    """The Gaussian frame files of a run by frame number (particle-only files left out)."""
    out: dict[int, list[Path]] = {}
    for f in sorted((run / "frames").glob("*.ply")):
        m = _FRAME.match(f.name)
        if m and m.group(1) != "particles":
            out.setdefault(int(m.group(2)), []).append(f)
    return out


def load_frame(files: list[Path], static: list):
    from raf.assets.gaussians import GaussianData, read_gaussian_ply

    parts = [read_gaussian_ply(f) for f in files] + static
    return GaussianData.concatenate(parts) if len(parts) > 1 else parts[0]


def _fps(run: Path) -> float:
    """The run's output frame rate (30 where its trajectory does not say)."""
    from raf.io.trajectory import Trajectory

    try:
        return float(Trajectory.read_meta(run).get("fps") or 30.0)
    except (RafError, OSError, KeyError, ValueError):
        return 30.0


def _recording(run: Path, out: Path):
    """A Rerun recording stream into ``out/render.rrd`` under the run's own recording id."""
    import rerun as rr

    from raf.io.run_dir import recording_id

    try:
        m = json.loads((run / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        raise RenderError(f"--rerun: {run / 'metrics.json'} is missing or unreadable; the recording id comes from it")
    rec = rr.RecordingStream("raf", recording_id=recording_id(m["scene"], m["ablation"], m["accuracy"], run))
    rec.save(str(out / "render.rrd"))
    return rec


def cameras_for(args, first, n_frames: int, run: Path | None = None, numbers=()):
    from raf.render.cameras import inria_cameras, keyframed, look_at, orbit

    if args.camera == "scene":  # the run's own scene.camera_path, at each frame's simulated time
        from omegaconf import OmegaConf

        saved = run / ".hydra" / "config.yaml"
        if not saved.is_file():
            raise RenderError(f"--camera scene: {saved} is missing; the camera path is read from it")
        keys = OmegaConf.to_container(OmegaConf.load(saved)).get("scene", {}).get("camera_path") or []
        return keyframed(keys, [n / _fps(run) for n in numbers], args.width, args.height)
    if args.camera not in ("orbit", "fixed"):
        cams = inria_cameras(Path(args.camera), args.width, args.height)
        if not 0 <= args.camera_index < len(cams):
            raise RenderError(f"--camera-index {args.camera_index}: {args.camera} has {len(cams)} cameras")
        return [cams[args.camera_index]] * n_frames
    lo, hi = np.percentile(first.means, 1, axis=0), np.percentile(first.means, 99, axis=0)
    target = 0.5 * (lo + hi)
    size = float(np.linalg.norm(hi - lo))
    distance = args.distance or 0.75 * size / math.tan(math.radians(args.fov) / 2)
    if args.camera == "fixed":
        e, a = math.radians(args.elevation), math.radians(args.azimuth)
        eye = target + distance * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        return [look_at(eye, target, fov_deg=args.fov, width=args.width, height=args.height)] * n_frames
    return orbit(target, distance, args.elevation, n_frames, args.fov, args.width, args.height, args.azimuth, args.turns)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="raf-render", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="run directories (several: side by side)")
    ap.add_argument("--out", type=Path, help="output folder (default: <run>/render)")
    ap.add_argument("--camera", default="orbit",
                    help="orbit, fixed, scene (the scene's camera_path keyframes), or an INRIA cameras.json")
    ap.add_argument("--camera-index", type=int, default=0, help="which camera of cameras.json")
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--fov", type=float, default=45.0, help="horizontal field of view, degrees")
    ap.add_argument("--elevation", type=float, default=25.0, help="orbit/fixed: degrees above the horizontal")
    ap.add_argument("--azimuth", type=float, default=-60.0, help="orbit/fixed: start angle about z, degrees")
    ap.add_argument("--turns", type=float, default=0.25, help="orbit: turns over the whole run")
    ap.add_argument("--distance", type=float, default=None, help="orbit/fixed: m from the target (default: fit)")
    ap.add_argument("--background", default="1,1,1", help="R,G,B in [0, 1]")
    ap.add_argument("--device", default="cpu", help="cpu or cuda:N")
    ap.add_argument("--no-video", action="store_true", help="PNG frames only")
    ap.add_argument("--rerun", action="store_true",
                    help="also write render.rrd: the images on the run's timelines, under the run's recording id, "
                         "so that `rerun <run>/recording.rrd <out>/render.rrd` shows them beside the scene")
    args = ap.parse_args(argv)
    try:
        return _render(args)
    except RafError as exc:
        print(f"raf-render: error: {exc}", file=sys.stderr)
        return 1


def _render(args) -> int:
    import imageio.v3 as iio

    from raf.assets.gaussians import read_gaussian_ply
    from raf.render.rasterize import render

    try:
        bg = [float(v) for v in args.background.split(",")]
    except ValueError:
        bg = []
    if len(bg) != 3:
        raise RenderError(f"--background {args.background!r}: give R,G,B, e.g. 1,1,1")
    runs = [Path(r) for r in args.runs]
    frames, statics = [], []
    for r in runs:
        f = frame_files(r)
        if not f:
            raise RenderError(f"{r}: no Gaussian frames under {r / 'frames'} (is it a raf-sim run of a scene with "
                              "Gaussian assets, with output.export_ply on?)")
        frames.append(f)
        statics.append([read_gaussian_ply(p) for p in sorted((r / "static").glob("*.ply"))])
    numbers = sorted(set.intersection(*(set(f) for f in frames)))
    if not numbers:
        raise RenderError(f"{[str(r) for r in runs]}: no frame number common to every run")
    out = args.out or runs[0] / "render"
    out.mkdir(parents=True, exist_ok=True)
    # the camera frames where the first run's Gaussians are at its first and last frames
    span = load_frame(frames[0][numbers[0]] + frames[0][numbers[-1]], statics[0])
    cams = cameras_for(args, span, len(numbers), runs[0], numbers)
    rec = _recording(runs[0], out) if args.rerun else None
    fps = _fps(runs[0])
    images, t0 = [], time.perf_counter()
    for k, n in enumerate(numbers):
        row = [render(load_frame(f[n], s), cams[k], bg, args.device) for f, s in zip(frames, statics)]
        img = (np.clip(np.concatenate(row, axis=1), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        iio.imwrite(out / f"frame_{n:05d}.png", img)
        images.append(img)
        if rec is not None:
            import rerun as rr

            rec.set_time("step", sequence=n)
            rec.set_time("sim_time", duration=n / fps)
            rec.log("render/camera", rr.Image(img))
    wall = time.perf_counter() - t0
    if rec is not None:
        rec.flush()  # everything logged is in render.rrd before the command returns
    if not args.no_video:
        import imageio.v2 as iio2

        h, w = images[0].shape[:2]
        pad = [(0, h % 2), (0, w % 2), (0, 0)]  # H.264 wants even sizes
        with iio2.get_writer(out / "video.mp4", fps=fps, codec="libx264", macro_block_size=2,
                             quality=8) as video:  # imageio-ffmpeg's own ffmpeg
            for i in images:
                video.append_data(np.pad(i, pad, mode="edge"))
    print(f"raf-render: {len(numbers)} frames of {len(runs)} run(s) at {args.width}x{args.height} in {wall:.1f} s "
          f"({len(numbers) / wall:.2f} frames/s on {args.device}) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
