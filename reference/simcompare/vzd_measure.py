# ViZDoom side of the observation comparison, on the authors' V1 map (Studio).
# venv: /tmp/vzd  (pip install vizdoom numpy pillow opencv-python-headless); map exported with
#   git -C <a clone of lionminhu/multitarget-visnav> archive HEAD multitarget_visnav/maps/V1 | tar -x -C /tmp/v1
# run: nice -n 19 /tmp/vzd/bin/python vzd_measure.py [episodes]  -> /tmp/simcompare/vzd.npz, vzd.json
# Observation as the authors' vizdoom_gym.py builds it: 160x120 CRCGCB + depth, stacked to
# (120,160,4), cv2.resize(..., (42,42), interpolation=cv2.INTER_AREA) (OpenCV is its default backend).
import json, math, os, random, sys
import cv2, numpy as np, vizdoom as vzd
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *

CFG = "/tmp/v1/multitarget_visnav/maps/V1/0/7x7.cfg"
OUT = "/tmp/simcompare"; os.makedirs(OUT, exist_ok=True)
N = int(sys.argv[1]) if len(sys.argv) > 1 else 1500
GV = vzd.GameVariable

g = vzd.DoomGame(); g.load_config(CFG)
g.set_labels_buffer_enabled(True); g.set_objects_info_enabled(True)
g.set_doom_map("map00"); g.init()

def new_episode():
    while True:
        g.new_episode()
        if int(g.get_game_variable(GV.USER7)) == 4:
            return

def obs42(s):
    a = np.concatenate([s.screen_buffer, s.depth_buffer[None]], 0).transpose(1, 2, 0)
    return cv2.resize(a, (42, 42), interpolation=cv2.INTER_AREA)

def pose():
    return (g.get_game_variable(GV.POSITION_X), g.get_game_variable(GV.POSITION_Y), g.get_game_variable(GV.ANGLE))

def objects_in_state(s):
    """One record per target object: geometry + label coverage in full res and in 42x42."""
    px, py, ang = pose()
    o42 = obs42(s)
    covs, recs = {}, []
    labels = {l.object_id: l for l in s.labels}
    for o in s.objects:
        if o.name not in VZD_CLASS:
            continue
        d, b, z, lat = rel_geometry(px, py, ang, o.position_x, o.position_y)
        r = dict(name=o.name, cls=VZD_CLASS[o.name], x=o.position_x, y=o.position_y, dist=d, bearing=b, z=z)
        l = labels.get(o.id)
        if l is not None:
            m = (s.labels_buffer == l.value).astype(np.float32)
            c = cv2.resize(m, (42, 42), interpolation=cv2.INTER_AREA)
            covs[o.id] = c
            r.update(px_full=int(m.sum()), area42=float(c.sum()), touched42=int((c > 1e-6).sum()),
                     xc=l.x + l.width / 2.0, w_full=l.width, h_full=l.height)
        else:
            r.update(px_full=0, area42=0.0, touched42=0)
        r["oid"] = o.id
        recs.append(r)
    anyc = sum(covs.values()) if covs else np.zeros((42, 42), np.float32)
    for r in recs:
        if r["oid"] in covs:
            cs = contrast_stats(o42[..., :3].astype(np.float64), covs[r["oid"]], anyc - covs[r["oid"]])
            if cs: r.update(cs)
    return o42, recs

first_frames, first_depth_full, records, goals = [], [], [], []
for ep in range(N):
    new_episode()
    s = g.get_state()
    o42, recs = objects_in_state(s)
    goal = random.randrange(4)
    goals.append(goal)
    for r in recs:
        r["ep"] = ep; r["goal"] = int(r["cls"] == goal)
    records += recs
    first_frames.append(o42)
    if ep < 200:
        first_depth_full.append(s.depth_buffer.copy())

# Picture episodes: first frame, then forward steps (4 tics each, like the authors' step()).
pics, pic_meta = [], []
FWD = [1, 0, 0]
for ep in range(8):
    new_episode()
    seq = [obs42(g.get_state())[..., :3]]
    poses = [pose()]
    for t in range(1, 7):
        for _ in range(4):
            g.make_action(FWD, 1)
            if g.is_episode_finished(): break
        if g.is_episode_finished():
            seq.append(seq[-1]); poses.append(poses[-1]); continue
        seq.append(obs42(g.get_state())[..., :3]); poses.append(pose())
    pics.append(np.stack(seq)); pic_meta.append(poses)

# More size samples while walking (random actions), to cover near distances and other poses.
walk = []
for ep in range(300):
    new_episode()
    for t in range(25):
        a = random.randrange(3); act = [0, 0, 0]; act[a] = 1
        for _ in range(4):
            g.make_action(act, 1)
            if g.is_episode_finished(): break
        if g.is_episode_finished(): break
        if t >= 1:
            _, recs = objects_in_state(g.get_state())
            walk += [r for r in recs if r["area42"] > 0]

# Random agent, the authors' reward/termination logic (episode ends on any pick-up; 25 steps).
succ = wrong = timeout = 0
R = 3000
for ep in range(R):
    new_episode(); goal = random.randrange(4); last = -1; res = None
    for t in range(25):
        a = random.randrange(3); act = [0, 0, 0]; act[a] = 1
        for _ in range(4):
            g.make_action(act, 1)
            if g.is_episode_finished(): break
            p = int(g.get_game_variable(GV.USER6))
            if p != last:
                res = "s" if p == goal else "w"; break
        if res or g.is_episode_finished(): break
    if res == "s": succ += 1
    elif res == "w": wrong += 1
    else: timeout += 1

np.savez_compressed(f"{OUT}/vzd.npz", first=np.stack(first_frames), goals=np.array(goals),
                    pics=np.stack(pics), depth_full=np.stack(first_depth_full))
json.dump(dict(records=records, walk=walk, pic_meta=pic_meta,
               random_agent=dict(episodes=R, success=succ, wrong=wrong, timeout=timeout)),
          open(f"{OUT}/vzd.json", "w"))
print("done", N, len(records), len(walk), succ / R, wrong / R)
