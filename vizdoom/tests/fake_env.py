"""A stand-in for lsa_env.py that speaks its protocol without ViZDoom, for the protocol's tests.

The player starts at (420, 420) and each forward tic moves it 10 units straight towards the
first thing the reset's commands placed; a frame's RGB bytes are all the episode's tic, its
depth bytes 255 minus it (op 3, the blind tic, sends none). FAKE_MODE=bad-version says hello
with version 99; die-at-tic-N writes a line to stderr and exits at tic N; stop-at-tic-N replies
"episode ended" from tic N.
"""
import math
import os
import struct
import sys

W, H = 160, 120
mode = os.environ.get("FAKE_MODE", "ok")
out, inp = sys.stdout.buffer, sys.stdin.buffer
if not os.path.isfile(sys.argv[1]):
    sys.exit(f"no cfg {sys.argv[1]}")
out.write(b"LSAV" + struct.pack("<HHH", 99 if mode == "bad-version" else 2, W, H))
out.flush()
x = y = 420.0
goal = None
tic = 0
while True:
    op = inp.read(1)
    if not op or op[0] == 0:
        break
    if op[0] == 1:
        (n,) = struct.unpack("<I", inp.read(4))
        lines = inp.read(n).decode().splitlines()
        first = lines[0].split()
        goal = (int(first[2]) / 65536.0, int(first[3]) / 65536.0)
        x = y = 420.0
        tic = 1
    else:
        button = inp.read(1)[0]
        tic += 1
        if button == 2:
            d = math.hypot(goal[0] - x, goal[1] - y)
            step = min(10.0, d)
            x += (goal[0] - x) / d * step if d > 0 else 0.0
            y += (goal[1] - y) / d * step if d > 0 else 0.0
    if mode == f"die-at-tic-{tic}":
        sys.stderr.write("fake env: dying as asked\n")
        sys.stderr.flush()
        sys.exit(1)
    frame = op[0] != 3
    if mode == f"stop-at-tic-{tic}":
        out.write(struct.pack("<BdddI", 1, 0.0, 0.0, 0.0, 0) + bytes(W * H * 4 * frame))
    else:
        out.write(struct.pack("<BdddI", 0, x, y, 259.19, tic))
        if frame:
            out.write(bytes([tic % 256]) * (W * H * 3) + bytes([255 - tic % 256]) * (W * H))
    out.flush()
