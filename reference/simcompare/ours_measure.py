# Our simulator's side of the observation comparison, on "studio".
# venv: reference/.venv (has lsa_sim).  run: nice -n 19 reference/.venv/bin/python ours_measure.py
# -> /tmp/simcompare/ours.npz, ours.json
# Target positions: env.layout() did not exist when this was written, so they are read from the
# top-down map env.render(i)[1] (exact class fill colours, 12x12-px squares; ~+-2 units).
# Target sizes: analytic, from render.rs's projection (90 deg HFOV, FX=21 px, FY=28 px, eye 41,
# sprite parts from look.rs), rasterised 8x8 per pixel and area-averaged; checked against the
# frames (pixels that differ from the empty-room frame at the fixed start pose).
import json, math, os, sys
import numpy as np, lsa_sim
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *

OUT = "/tmp/simcompare"; os.makedirs(OUT, exist_ok=True)
NENV, ROUNDS = 64, int(sys.argv[1]) if len(sys.argv) > 1 else 60

P = lambda dx, hw, b, t, rgb: (dx, hw, b, t, rgb)
LOOKS = {  # main colour in the top-down map -> (variant name, class, parts)  (look.rs)
    (215, 30, 30): ("RedCard", 0, [P(0, 7, 0, 16, (215, 30, 30)), P(0, 7, 12, 16, (235, 235, 235))]),
    (35, 60, 225): ("BlueCard", 0, [P(0, 7, 0, 16, (35, 60, 225)), P(0, 7, 12, 16, (235, 235, 235))]),
    (45, 175, 50): ("GreenArmor", 1, [P(0, 15, 0, 17, (45, 175, 50)), P(0, 5, 4, 14, (20, 95, 25))]),
    (235, 205, 40): ("YellowSkull", 2, [P(0, 8, 0, 16, (235, 205, 40)), P(0, 6, 9, 12, (45, 30, 20))]),
    (60, 105, 240): ("BlueSkull", 2, [P(0, 8, 0, 16, (60, 105, 240)), P(0, 6, 9, 12, (45, 30, 20))]),
    (70, 130, 255): ("HealthBonus", 3, [P(0, 5, 0, 14, (70, 130, 255)), P(0, 3, 14, 18, (215, 215, 230))]),
    (130, 205, 85): ("ArmorBonus", 3, [P(0, 8, 0, 12, (130, 205, 85)), P(0, 5, 12, 15, (95, 160, 60))]),
}
X48, X816, Y816, Y48 = 13.5, 304.5, 14.5, 305.5  # wall-line centres in the 320-px map

def parse_topdown(m):
    out = []
    for col, (name, cls, parts) in LOOKS.items():
        ys, xs = np.nonzero(np.all(m == np.array(col, np.uint8), axis=2))
        if len(xs) == 0:
            continue
        cx = (xs.min() + xs.max()) / 2.0; cy = (ys.min() + ys.max()) / 2.0
        x = 48 + (cx - X48) / (X816 - X48) * 768; y = 816 - (cy - Y816) / (Y48 - Y816) * 768
        out.append(dict(name=name, cls=cls, x=x, y=y, npx=int(len(xs))))
    return out

SS = 8
def coverage_map(parts, z, lat):
    """Area coverage of a sprite on the 42x42 frame, per render.rs (no wall occlusion in Studio)."""
    if z < 4:
        return np.zeros((42, 42))
    hi = np.zeros((42 * SS, 42 * SS), bool)
    c = 21 + lat * 21 / z
    g = (np.arange(42 * SS) + 0.5) / SS
    for dx, hw, b, t, _ in parts:
        x0, x1 = c + (dx - hw) * 21 / z, c + (dx + hw) * 21 / z
        y0, y1 = 21 - (t - 41) * 28 / z, 21 - (b - 41) * 28 / z
        hi |= ((g >= y0) & (g < y1))[:, None] & ((g >= x0) & (g < x1))[None, :]
    return hi.reshape(42, SS, 42, SS).mean((1, 3))

env = lsa_sim.make("studio", NENV, seed=12345)
frames, depths, recs, goals = [], [], [], []
ep = 0
for r in range(ROUNDS):
    o, info = env.reset()
    ob = o["obs"]
    for i in range(NENV):
        f = ob[i, 12:16].transpose(1, 2, 0)  # newest frame (all 4 equal after reset)
        _, m = env.render(i)
        objs = parse_topdown(m)
        g = int(o["instruction"][i])
        covs = []
        for t in objs:
            d, b, z, lat = rel_geometry(*START, HEADING_DEG, t["x"], t["y"])
            cm = coverage_map(LOOKS[[k for k, v in LOOKS.items() if v[0] == t["name"]][0]][2], z, lat)
            covs.append(cm)
            t.update(dist=d, bearing=b, z=z, area42=float(cm.sum()), touched42=int((cm > 1e-6).sum()),
                     ep=ep, goal=int(t["cls"] == g))
        for k, t in enumerate(objs):
            other = sum(covs[:k] + covs[k + 1:]) if len(covs) > 1 else np.zeros((42, 42))
            cs = contrast_stats(f[..., :3].astype(np.float64), covs[k], other)
            if cs: t.update(cs)
            t["_cov"] = covs[k]
        frames.append(f); goals.append(g)
        recs.append(objs)
        ep += 1

F = np.stack(frames)
bg = np.median(F, axis=0).astype(np.uint8)  # the empty room at the fixed start pose
# check the analytic sizes against the frames: pixels that differ from the empty room
flat = []
for e, objs in enumerate(recs):
    diff = np.abs(F[e, ..., :3].astype(int) - bg[..., :3].astype(int)).max(2) > 0
    pred = sum([t["_cov"] for t in objs]) if objs else np.zeros((42, 42))
    for t in objs:
        own = t["_cov"] > 1e-6
        t["touched42_frame"] = int((diff & dilate(own, 1)).sum()) if own.any() else int(0)
        t["n_objs_overlap"] = int(((pred - t["_cov"]) > 0)[own].sum())
        del t["_cov"]
        flat.append(t)
    recs[e] = None

# picture episodes + forward steps
env2 = lsa_sim.make("studio", 8, seed=777)
o, _ = env2.reset(); seq = [o["obs"][:, 12:15].transpose(0, 2, 3, 1)]
for t in range(1, 7):
    o, *_ = env2.step(np.full(8, 2)); seq.append(o["obs"][:, 12:15].transpose(0, 2, 3, 1))
pics = np.stack(seq, 1)

# random agent
env3 = lsa_sim.make("studio", 256, seed=99); env3.reset()
rng = np.random.default_rng(0); S = W = E = 0
while E < 100000:
    o, rew, term, trunc, info = env3.step(rng.integers(0, 3, 256))
    done = term | trunc
    E += int(done.sum()); S += int(np.asarray(info["success"])[done].sum())
    W += int((term & ~np.asarray(info["success"]).astype(bool)).sum())

np.savez_compressed(f"{OUT}/ours.npz", first=F, bg=bg, goals=np.array(goals), pics=pics)
json.dump(dict(records=flat, random_agent=dict(episodes=E, success=S, wrong=W)), open(f"{OUT}/ours.json", "w"))
print("done", ep, len(flat), S / E, W / E)
