import sys, time, json
from pathlib import Path
root = Path(sys.argv[1]); scene = sys.argv[2]; acc = sys.argv[3]
sys.path.insert(0, str(root))
import numpy as np
import raf
assert Path(raf.__file__).resolve().parent == (root / "raf").resolve(), raf.__file__
from raf.config import compose
from raf.kernel.world import World
cfg = compose([f"scene={scene}", f"accuracy={acc}", "device=cpu"])
w = World.build(cfg, log=lambda *a: None)
t = time.perf_counter()
for _ in range(w.n_steps):
    w.step()
t = time.perf_counter() - t
pos = w.bodies.poses()[1]
print(json.dumps(dict(root=str(root), step_s=round(t, 2), substeps=w.substeps, pos=np.round(np.asarray(pos), 4).tolist())))
