"""Rigid-body cases (Newton XPBD through RAF's World): a bouncing ball's apex heights against
h_k = e^(2k) h0, and a sliding block's stopping distance against v0^2 / (2 mu g). A contact's
coefficients are the mean of its two shapes' (Newton XPBD's rule), so the ball and the static
world get different materials here: a body that took the static world's would fail."""

from __future__ import annotations

import numpy as np
from omegaconf import OmegaConf, open_dict

from raf.validation.case import Check, Curve, Stopwatch, case, device, quiet

G = 9.81
SLAB_TOP = 0.0275  # block_drop's slab top, m
# the ablation's ideal plane (a Newton plane primitive): on a triangle mesh, Newton's box-vs-
# triangle contacts at the mesh's internal edges push a sliding box sideways (docs/coupling/bodies.md)
PLANE = ["ablation=no_static_mesh", "scene.ground_plane_z=0.0"]



def world_with(bodies: dict, extra=()):
    """block_drop at draft accuracy with its MPM block replaced by the given rigid bodies."""
    from raf.config import BodyConfig, compose
    from raf.engine.build import build_world

    cfg = compose([f"device={device()}", "scene=block_drop", "accuracy=draft", "~scene.dynamic.block"] + list(extra))
    with open_dict(cfg):
        cfg.scene.bodies = {k: OmegaConf.merge(OmegaConf.structured(BodyConfig), v) for k, v in bodies.items()}
    return build_world(cfg, log=quiet)


def bouncing_ball(e_ball: float = 0.9, e_static: float = 0.5, r: float = 0.02, h0: float = 0.2,
                  fps: float = 250.0) -> dict:
    """A ball dropped h0 above the slab, sampled ``fps`` times a second: its first three apexes."""
    w = world_with({"ball": dict(kind="rigid", shape="sphere", radius=r, restitution=e_ball,
                                 transform={"position": [0, 0, SLAB_TOP + r + h0]})},
                   [f"scene.fps={fps}", "scene.duration=1.2", f"scene.contact.restitution={e_static}"])
    z, t = [], []
    for _ in range(w.n_steps):
        w.step()
        z.append(w.solvers["rigid"].frames()[1][0][2] - SLAB_TOP - r)
        t.append(w.time)
    z = np.array(z)
    apex = [z[i] for i in range(1, len(z) - 1) if z[i] >= z[i - 1] and z[i] > z[i + 1] and z[i] > 1e-3]
    e = 0.5 * (e_ball + e_static)
    return {"world": w, "t": np.array(t), "z": z, "apex": np.array(apex[:3]),
            "expected": h0 * e ** (2 * np.arange(1, 4))}


def sliding_block(v0: float = 1.0, a: float = 0.02, mu_block: float = 0.5, mu_plane: float = 0.1) -> dict:
    """A box of half-size a launched at v0 along the plane: where it stops."""
    w = world_with({"block": dict(kind="rigid", shape="box", size=[2 * a] * 3, friction=mu_block,
                                  transform={"position": [-0.1, 0, a]}, velocity=[v0, 0, 0])},
                   PLANE + ["scene.fps=50", "scene.duration=0.5", f"scene.contact.friction={mu_plane}"])
    for _ in range(w.n_steps):
        w.step()
    _, pos, v, _ = w.solvers["rigid"].frames()
    mu = 0.5 * (mu_block + mu_plane)
    return {"world": w, "distance": float(pos[0][0] + 0.1), "expected": v0**2 / (2 * mu * G),
            "lateral": float(abs(pos[0][1])), "speed": float(np.linalg.norm(v[0]))}


@case("rigid_contact")
def rigid_case(size: str) -> list[Check]:
    with Stopwatch() as sw:
        b = bouncing_ball(fps=1000.0)  # 1 ms frames: the sampled apex is within 2 um of the true one
    err = (b["apex"] - b["expected"]) / b["expected"]
    k = int(np.argmax(np.abs(err)))
    ks = [1, 2, 3]
    curve = Curve("bounce k", "apex height above the slab (m)", {"RAF (Newton XPBD)": (ks, b["apex"].tolist())},
                  reference=("e^(2k) h0", ks, b["expected"].tolist()),
                  band=((0.95 * b["expected"]).tolist(), (1.05 * b["expected"]).tolist()))
    out = [Check("rigid_contact", "rigid", "bounce apex heights (first three)",
                 "restitution: h_k = e^(2k) h0, e = mean of the two materials'", float(b["apex"][k]),
                 float(b["expected"][k]), float(err[k]), 0.05, resolution="draft, 1 ms frames",
                 wall_s=sw.s, note="largest of the three errors", curve=curve)]
    with Stopwatch() as sw:
        s = sliding_block()
    out.append(Check("rigid_contact", "rigid", "sliding distance", "Coulomb: v0^2 / (2 mu g)", s["distance"],
                     s["expected"], s["distance"] / s["expected"] - 1, 0.03, resolution="draft (2 ms substeps)",
                     wall_s=sw.s))
    return out
