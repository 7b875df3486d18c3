"""``raf-render``: a run's recoupled Gaussians as images and a video.

    raf-render outputs/gs_drop/<run> --out renders/gs_drop              # an orbit, 1280 x 720
    raf-render <run> --camera capture/cameras.json --camera-index 3     # a capture's own camera
    raf-render <run> --camera fixed --elevation 20 --azimuth 45         # one camera for every frame
    raf-render <run> --camera scene                                     # the scene's camera_path keyframes
    raf-render multirun/gs_drop/<time>/* --out renders/ablations        # the runs side by side

Each frame draws every dynamic asset's Gaussians of that frame (``frames/<asset>_NNNNN.ply``),
its fluids and blocks as particle splats, its cloths and soft-body meshes as surface splats,
and the static captures the scene renders (``static/<name>.ply``) or else its static collision
mesh in grey (raf/render/frames.py), with the standard 3DGS rasteriser (raf/render/rasterize.py,
Warp: the same code on the CPU and on CUDA). It writes ``frame_NNNNN.png`` for every frame and
``video.mp4`` at the run's frame rate. With several runs (an ablation sweep), each image holds
them side by side, left to right in the order given, seen from the same camera, each panel
labelled with what differs between the runs (their swept overrides, e.g.
``ablation=no_coupling``; ``--labels`` to name them yourself).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from raf.errors import RafError
from raf.render.frames import RenderError, RunFrames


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


def panel_labels(runs: list[Path], given: str) -> list[str]:
    """One label per run: ``given`` split at commas, none for ``none``, and for ``auto`` the
    overrides whose values differ between the runs (their directory names where none do; no
    label for a single run)."""
    if given == "none" or (given == "auto" and len(runs) == 1):
        return [""] * len(runs)
    if given != "auto":
        labels = [t.strip() for t in given.split(",")]
        if len(labels) != len(runs):
            raise RenderError(f"--labels {given!r}: {len(labels)} labels for {len(runs)} runs")
        return labels
    from raf.experiments.sweep import load_jobs, swept_keys

    jobs = [load_jobs([r])[0] if (r / ".hydra").is_dir() else None for r in runs]
    keys = swept_keys([j for j in jobs if j is not None]) if all(jobs) else []
    if not keys:
        return [r.resolve().name for r in runs]
    return [", ".join(f"{k.split('.')[-1]}={j.overrides.get(k, '-')}" for k in keys) for j in jobs]


def labelled(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` (uint8 RGB) with ``text`` in its top-left corner on a light box."""
    if not text:
        return img
    from PIL import Image, ImageDraw, ImageFont

    h = img.shape[0]
    font = ImageFont.load_default(size=max(10, h // 22))
    pic = Image.fromarray(img).convert("RGBA")
    layer = Image.new("RGBA", pic.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    pad = max(3, h // 90)
    x0, y0, x1, y1 = draw.textbbox((2 * pad, 2 * pad), text, font=font)
    draw.rectangle((x0 - pad, y0 - pad, x1 + pad, y1 + pad), fill=(255, 255, 255, 200))
    draw.text((2 * pad, 2 * pad), text, font=font, fill=(20, 20, 20, 255))
    return np.asarray(Image.alpha_composite(pic, layer).convert("RGB"))


def cameras_for(args, points: np.ndarray, n_frames: int, run: Path | None = None, numbers=(), fps: float = 30.0):
    """``n_frames`` cameras as ``args`` asks (raf-render's options), framing ``points`` for an
    orbit or a fixed camera; the scene's camera path is read from ``run`` and sampled at the
    frames ``numbers``, ``fps`` apart."""
    from raf.render.cameras import inria_cameras, keyframed, look_at, orbit

    if args.camera == "scene":  # the run's own scene.camera_path, at each frame's simulated time
        from omegaconf import OmegaConf

        saved = run / ".hydra" / "config.yaml"
        if not saved.is_file():
            raise RenderError(f"--camera scene: {saved} is missing; the camera path is read from it")
        keys = OmegaConf.to_container(OmegaConf.load(saved)).get("scene", {}).get("camera_path") or []
        return keyframed(keys, [n / fps for n in numbers], args.width, args.height)
    if args.camera not in ("orbit", "fixed"):
        cams = inria_cameras(Path(args.camera), args.width, args.height)
        if not 0 <= args.camera_index < len(cams):
            raise RenderError(f"--camera-index {args.camera_index}: {args.camera} has {len(cams)} cameras")
        return [cams[args.camera_index]] * n_frames
    lo, hi = np.percentile(points, 1, axis=0), np.percentile(points, 99, axis=0)
    target = 0.5 * (lo + hi)
    size = float(np.linalg.norm(hi - lo))
    distance = args.distance or 0.75 * size / math.tan(math.radians(args.fov) / 2)
    if args.camera == "fixed":
        e, a = math.radians(args.elevation), math.radians(args.azimuth)
        eye = target + distance * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        return [look_at(eye, target, fov_deg=args.fov, width=args.width, height=args.height)] * n_frames
    return orbit(target, distance, args.elevation, n_frames, args.fov, args.width, args.height, args.azimuth, args.turns)


def parser() -> argparse.ArgumentParser:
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
    ap.add_argument("--static-mesh", choices=("auto", "on", "off"), default="auto",
                    help="draw the static collision mesh as grey surface splats: auto (where no static capture is "
                         "drawn), on, off")
    ap.add_argument("--no-ghost", action="store_true",
                    help="draw the static mesh solid where it hides what moves (default: faint there)")
    ap.add_argument("--labels", default="auto",
                    help="panel labels: auto (what differs between the runs), none, or one per run, comma-separated")
    ap.add_argument("--no-video", action="store_true", help="PNG frames only")
    ap.add_argument("--rerun", action="store_true",
                    help="also write render.rrd: the images on the run's timelines, under the run's recording id, "
                         "so that `rerun <run>/recording.rrd <out>/render.rrd` shows them beside the scene")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return _render(args)
    except RafError as exc:
        print(f"raf-render: error: {exc}", file=sys.stderr)
        return 1


def _render(args) -> int:
    import imageio.v3 as iio

    from raf.render.rasterize import render

    try:
        bg = [float(v) for v in args.background.split(",")]
    except ValueError:
        bg = []
    if len(bg) != 3:
        raise RenderError(f"--background {args.background!r}: give R,G,B, e.g. 1,1,1")
    runs = [Path(r) for r in args.runs]
    content = []
    for r in runs:
        c = RunFrames(r, args.static_mesh)
        if not c.numbers:
            raise RenderError(f"{r}: no frames to draw under {r / 'frames'} (is it a raf-sim run, with "
                              "output.export_ply and output.export_particles on?)")
        content.append(c)
    numbers = sorted(set.intersection(*(set(c.numbers) for c in content)))
    if not numbers:
        raise RenderError(f"{[str(r) for r in runs]}: no frame number common to every run")
    labels = panel_labels(runs, args.labels)
    out = args.out or runs[0] / "render"
    out.mkdir(parents=True, exist_ok=True)
    # the camera frames the first run at its first and last frames
    span = content[0].span([numbers[0], numbers[-1]])
    if not len(span):
        raise RenderError(f"{runs[0]}: nothing to draw in frames {numbers[0]} and {numbers[-1]}")
    fps = content[0].fps
    cams = cameras_for(args, span, len(numbers), runs[0], numbers, fps)
    rec = _recording(runs[0], out) if args.rerun else None

    def panel(c: RunFrames, n: int, cam, text: str) -> np.ndarray:
        rgb = render(c.frame(n, cam, ghost=not args.no_ghost), cam, bg, args.device)
        return labelled((np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8), text)

    images, t0 = [], time.perf_counter()
    for k, n in enumerate(numbers):
        img = np.concatenate([panel(c, n, cams[k], text) for c, text in zip(content, labels)], axis=1)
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
