# Reads /tmp/simcompare/{vzd,ours}.{json,npz} (from vzd_measure.py and ours_measure.py) and writes
# the pictures into docs/learning-check/ and the numbers into /tmp/simcompare/summary.json.
# venv: either (/tmp/vzd or reference/.venv; needs numpy + pillow).
import json, math, os, sys
import numpy as np
from PIL import Image, ImageDraw
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *

D = "/tmp/simcompare"; DOCS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "learning-check"); os.makedirs(DOCS, exist_ok=True)
vj, oj = json.load(open(f"{D}/vzd.json")), json.load(open(f"{D}/ours.json"))
vn, on = np.load(f"{D}/vzd.npz"), np.load(f"{D}/ours.npz")
V, O = vj["records"], oj["records"]
S = {}

def by_ep(recs):
    e = {}
    for r in recs: e.setdefault(r["ep"], []).append(r)
    return e
VE, OE = by_ep(V), by_ep(O)

# --- size vs distance (targets well inside the view, unoccluded) ---
def size_table(recs, key_occl):
    rows = []
    for lo, hi in zip(DIST_BINS[:-1], DIST_BINS[1:]):
        sel = [r for r in recs if lo <= r["dist"] < hi and abs(r["bearing"]) < 35 and r["area42"] > 0 and key_occl(r)]
        if not sel: rows.append((lo, hi, 0, None, None, None)); continue
        rows.append((lo, hi, len(sel), float(np.mean([r["area42"] for r in sel])),
                     float(np.mean([r["touched42"] for r in sel])), float(np.mean([r.get("px_full", 0) for r in sel]))))
    return rows
S["size_vzd"] = size_table(V + vj["walk"], lambda r: True)
S["size_ours"] = size_table(O, lambda r: r.get("n_objs_overlap", 0) == 0)
S["size_ours_framecheck"] = [(lo, hi, float(np.mean([r["touched42_frame"] for r in O if lo <= r["dist"] < hi and abs(r["bearing"]) < 35 and r["area42"] > 0] or [np.nan])))
                             for lo, hi in zip(DIST_BINS[:-1], DIST_BINS[1:])]
def per_variant(recs, lo=150, hi=300):
    out = {}
    for r in recs:
        if lo <= r["dist"] < hi and abs(r["bearing"]) < 35 and r["area42"] > 0:
            # normalise to 200 units: area ~ 1/z^2
            out.setdefault(r["name"], []).append(r["area42"] * (r["z"] / 200.0) ** 2)
    return {k: (len(v), float(np.mean(v))) for k, v in sorted(out.items())}
S["area_at_200_vzd"] = per_variant(V + vj["walk"]); S["area_at_200_ours"] = per_variant(O)

# --- horizontal FOV (ViZDoom from label centres) ---
fs = [(80 - r["xc"]) / math.tan(math.radians(r["bearing"])) for r in V if r["area42"] > 0 and 10 < abs(r["bearing"]) < 40 and r["px_full"] > 20]
f = float(np.median(fs)); S["vzd_focal_px_160"] = f; S["vzd_hfov_deg"] = 2 * math.degrees(math.atan(80 / f))
S["vzd_max_abs_bearing_seen"] = max(abs(r["bearing"]) for r in V if r["area42"] > 0)
S["ours_max_abs_bearing_seen"] = max(abs(r["bearing"]) for r in O if r["touched42_frame"] > 0)

# --- in view at the first frame ---
def first_view(E, key):
    n = len(E); goal_in = any_in = goal_1px = 0; nearest = []
    for e, rs in E.items():
        gi = [r for r in rs if r["goal"]]
        goal_in += any(key(r) > 0 for r in gi); goal_1px += any(r["area42"] >= 1 for r in gi)
        any_in += any(key(r) > 0 for r in rs)
        nearest.append(min(r["dist"] for r in rs))
    nearest = np.array(nearest)
    return dict(episodes=n, goal_touches_a_pixel=goal_in / n, goal_covers_ge_1px=goal_1px / n, any_target_in_view=any_in / n,
                nearest_target_mean=float(nearest.mean()), nearest_lt_100=float((nearest < 100).mean()), nearest_lt_150=float((nearest < 150).mean()))
S["first_vzd"] = first_view(VE, lambda r: r["area42"])
S["first_ours"] = first_view(OE, lambda r: r["touched42_frame"])
S["first_ours_analytic"] = first_view(OE, lambda r: r["area42"])
def spawn(recs):
    d = np.array([r["dist"] for r in recs])
    return dict(n=len(d), mean=float(d.mean()), lt_100=float((d < 100).mean()), lt_200=float((d < 200).mean()), gt_450=float((d > 450).mean()))
S["spawn_vzd"], S["spawn_ours"] = spawn(V), spawn(O)

# --- contrast ---
def contrast(recs):
    out = {}
    for r in recs:
        if "weber" in r and r["area42"] >= 3:
            out.setdefault(r["name"], []).append(r)
    res = {}
    for k, v in sorted(out.items()):
        res[k] = dict(n=len(v), t_lum=float(np.mean([r["t_lum"] for r in v])), s_lum=float(np.mean([r["s_lum"] for r in v])),
                      abs_weber=float(np.mean([abs(r["weber"]) for r in v])), rgb_dist=float(np.mean([r["rgb_dist"] for r in v])),
                      t_rgb=np.mean([r["t_rgb"] for r in v], 0).round().tolist())
    return res
S["contrast_vzd"], S["contrast_ours"] = contrast(V + vj["walk"]), contrast(O)

# --- scene: bands, depth, episode-to-episode variation ---
def scene(F):
    F = F.astype(np.float64); L = lum(F[..., :3])
    return dict(ceiling_lum=float(L[:, 0:4].mean()), wall_lum=float(L[:, 19:24].mean()), floor_lum=float(L[:, 38:42].mean()),
                frame_lum_std=float(L.reshape(len(L), -1).std(1).mean()),
                across_episode_std=float(L.std(0).mean()),
                depth_rows=[float(F[:, r, :, 3].mean()) for r in (0, 10, 15, 21, 27, 32, 41)],
                depth_min=float(F[..., 3].min()), depth_max=float(F[..., 3].max()))
S["scene_vzd"], S["scene_ours"] = scene(vn["first"]), scene(on["first"])
# depth scale: centre columns at the horizon, straight ahead to the south wall y=48
h = math.radians(HEADING_DEG); dist_ahead = (420 - 48) / abs(math.sin(h))
S["depth_scale"] = dict(dist_ahead=dist_ahead,
                        vzd_full_centre=float(vn["depth_full"][:, 58:62, 78:82].mean()),
                        vzd_42_centre=float(vn["first"][:, 20:22, 20:22, 3].astype(float).mean()),
                        ours_42_centre=float(on["first"][:, 20:22, 20:22, 3].astype(float).mean()))
S["random_vzd"], S["random_ours"] = vj["random_agent"], oj["random_agent"]

def knn(recs, feats, k=5):
    R = [r for r in recs if "t_rgb" in r and r["area42"] >= 3]
    X = np.array([feats(r) for r in R], float); y = np.array([r["cls"] for r in R]); yv = np.array([r["name"] for r in R])
    X = (X - X.mean(0)) / (X.std(0) + 1e-9)
    d = ((X[:, None] - X[None]) ** 2).sum(-1); np.fill_diagonal(d, np.inf)
    nn = np.argsort(d, 1)[:, :k]
    pred = np.array([np.bincount(y[i], minlength=4).argmax() for i in nn])
    conf = {n: float((pred[yv == n] == y[yv == n]).mean()) for n in sorted(set(yv))}
    return dict(n=len(R), class_acc=float((pred == y).mean()), per_variant=conf)
col = lambda r: r["t_rgb"]
colsize = lambda r: r["t_rgb"] + [math.log(r["area42"] * r["z"] ** 2)]
S["knn_colour_vzd"], S["knn_colour_ours"] = knn(V + vj["walk"], col), knn(O, col)
S["knn_colour_size_vzd"], S["knn_colour_size_ours"] = knn(V + vj["walk"], colsize), knn(O, colsize)
json.dump(S, open(f"{D}/summary.json", "w"), indent=1)

# --- pictures ---
K = 6; GAP = 6
def tile(img): return upscale(np.asarray(img, np.uint8)[..., :3], K)
def grid(rows, gap=GAP, sep_after=None):
    h = rows[0][0].shape[0]; w = rows[0][0].shape[1]
    ncol = len(rows[0]); extra = 4 * gap if sep_after is not None else 0
    out = np.full((len(rows) * (h + gap), ncol * (w + gap) + extra, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j, t in enumerate(r):
            x = j * (w + gap) + (extra if sep_after is not None and j > sep_after else 0)
            out[i * (h + gap): i * (h + gap) + h, x: x + w] = t
    return out
steps = [0, 2, 4, 6]
rows = [[tile(vn["pics"][e, s]) for s in steps] + [tile(on["pics"][e, s]) for s in steps] for e in range(8)]
img = grid(rows, sep_after=3)
im = Image.fromarray(np.vstack([np.full((24, img.shape[1], 3), 255, np.uint8), img])); dr = ImageDraw.Draw(im)
dr.text((4, 4), "ViZDoom (authors' V1 map, cv2 INTER_AREA 160x120->42x42): steps 0,2,4,6 forward", fill=(0, 0, 0))
dr.text((img.shape[1] // 2 + 10, 4), "ours (lsa_sim studio): steps 0,2,4,6 forward", fill=(0, 0, 0))
im.save(f"{DOCS}/vizdoom_vs_ours.png")

def pick(E, F, d, name=None, tol=30, maxb=15):
    best = None
    for e, rs in E.items():
        vis = [r for r in rs if r["area42"] > 0]
        for r in vis:
            if abs(r["bearing"]) < maxb and abs(r["dist"] - d) < tol and (name is None or r["name"] == name) and len(vis) == 1:
                sc = abs(r["dist"] - d) + abs(r["bearing"])
                if best is None or sc < best[0]: best = (sc, e, r)
    return best
rows, lab = [], []
for d, mb in ((150, 15), (300, 15), (480, 42)):  # nothing lies 500 units straight ahead of the start (wall at 379)
    row = []
    for name in ("RedCard", "GreenArmor", "YellowSkull", "HealthBonus"):
        bv, bo = pick(VE, vn["first"], d, name, 40, mb), pick(OE, on["first"], d, name, 40, mb)
        row += [tile(vn["first"][bv[1]]) if bv else np.full((252, 252, 3), 200, np.uint8),
                tile(on["first"][bo[1]]) if bo else np.full((252, 252, 3), 200, np.uint8)]
        lab.append((d, name, bv and (round(bv[2]["dist"]), round(bv[2]["bearing"]), round(bv[2]["area42"], 1)), bo and (round(bo[2]["dist"]), round(bo[2]["bearing"]), round(bo[2]["area42"], 1))))
    rows.append(row)
img = grid(rows)
im = Image.fromarray(np.vstack([np.full((24, img.shape[1], 3), 255, np.uint8), img])); dr = ImageDraw.Draw(im)
dr.text((4, 4), "rows: target at ~150, ~300 units straight ahead, ~480 units up to 42 deg off-axis; start pose. Pairs: ViZDoom | ours for RedCard, GreenArmor, YellowSkull, HealthBonus", fill=(0, 0, 0))
im.save(f"{DOCS}/same_distance.png")
S["same_distance_picks"] = lab

# close-ups of every variant at ~120 units
rows = []
for name in ("RedCard", "BlueCard", "GreenArmor", "YellowSkull", "BlueSkull", "HealthBonus", "ArmorBonus"):
    bv, bo = pick(VE, vn["first"], 110, name, 60), pick(OE, on["first"], 110, name, 60)
    rows.append([tile(vn["first"][bv[1]]) if bv else np.full((252, 252, 3), 200, np.uint8),
                 tile(on["first"][bo[1]]) if bo else np.full((252, 252, 3), 200, np.uint8)])
img = np.hstack([np.vstack([r[0] for r in rows]), np.full((len(rows) * 252, GAP, 3), 255, np.uint8), np.vstack([r[1] for r in rows])])
Image.fromarray(img).save(f"{DOCS}/variants_closeup.png")
# depth planes, first frame, side by side (ViZDoom raw 0..255, ours raw)
dv, do = vn["first"][0, ..., 3], on["first"][0, ..., 3]
dd = np.hstack([upscale(np.repeat(dv[..., None], 3, 2), K), np.full((252, GAP, 3), 255, np.uint8), upscale(np.repeat(do[..., None], 3, 2), K)])
Image.fromarray(dd.astype(np.uint8)).save(f"{DOCS}/depth_first_frame.png")
json.dump(S, open(f"{D}/summary.json", "w"), indent=1)
print(json.dumps(S, indent=1))
