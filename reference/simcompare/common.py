# Shared helpers for the ViZDoom-vs-ours observation comparison (numpy only; any venv).
# Run scripts with: nice -n 19 <venv>/bin/python <script>
import math
import numpy as np

START = (420.0, 420.0)
HEADING_DEG = 259.194946349411  # V1's start heading (both simulators)
CLASS_NAMES = ["Card", "Armor", "Skull", "Bonus"]
VZD_CLASS = {"RedCard": 0, "BlueCard": 0, "GreenArmor": 1, "RedArmor": 1,
             "YellowSkull": 2, "BlueSkull": 2, "HealthBonus": 3, "ArmorBonus": 3}
DIST_BINS = [0, 100, 150, 200, 250, 300, 400, 500, 600, 800]


def rel_geometry(px, py, heading_deg, ox, oy):
    """distance, bearing relative to heading (deg, + = left), perpendicular depth, lateral (+ = right)."""
    h = math.radians(heading_deg)
    rx, ry = ox - px, oy - py
    fwd = rx * math.cos(h) + ry * math.sin(h)
    lat = rx * math.sin(h) - ry * math.cos(h)
    d = math.hypot(rx, ry)
    bearing = math.degrees(math.atan2(-lat, fwd))
    return d, bearing, fwd, lat


def lum(rgb):
    rgb = np.asarray(rgb, dtype=np.float64)
    return 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]


def dilate(mask, r):
    out = mask.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            sh = np.zeros_like(mask)
            ys = slice(max(dy, 0), mask.shape[0] + min(dy, 0))
            yd = slice(max(-dy, 0), mask.shape[0] + min(-dy, 0))
            xs = slice(max(dx, 0), mask.shape[1] + min(dx, 0))
            xd = slice(max(-dx, 0), mask.shape[1] + min(-dx, 0))
            sh[yd, xd] = mask[ys, xs]
            out |= sh
    return out


def contrast_stats(rgb42, cov, any_cov):
    """rgb42: (42,42,3); cov: this target's coverage map; any_cov: all targets' coverage.
    Returns target mean RGB (pixels >=0.75 covered), surround mean RGB (2-px ring, no target)."""
    core = cov >= 0.75
    if core.sum() == 0:
        return None
    ring = dilate(cov > 0, 2) & (any_cov == 0)
    if ring.sum() == 0:
        return None
    t = rgb42[core].reshape(-1, 3).mean(0)
    s = rgb42[ring].reshape(-1, 3).mean(0)
    lt, ls = lum(t), lum(s)
    return dict(t_rgb=t.tolist(), s_rgb=s.tolist(), t_lum=float(lt), s_lum=float(ls),
                weber=float((lt - ls) / max(ls, 1.0)), rgb_dist=float(np.linalg.norm(t - s)))


def upscale(img, k=6):
    return np.kron(img, np.ones((k, k, 1), dtype=img.dtype))
