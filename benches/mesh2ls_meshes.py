#!/usr/bin/env python3
"""Meshes for benches/mesh2ls_open_vs_vdb_tool.sh (issue 15): open bunnies, an open room, and the
8 000-corner star prism (n-gon caps, and the same surface fan-triangulated from the centre for
vdb_tool, which refuses 8000-gons). Deterministic (fixed seed). Usage: mesh2ls_meshes.py BUNNY.obj OUTDIR"""
import math, random, sys, os

bunny, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)
verts, faces = [], []
for line in open(bunny):
    s = line.split()
    if not s:
        continue
    if s[0] == 'v':
        verts.append(tuple(float(x) for x in s[1:4]))
    elif s[0] == 'f':
        faces.append([int(x.split('/')[0]) for x in s[1:]])

def write(path, vs, fs):
    with open(path, 'w') as f:
        for v in vs:
            f.write('v %.17g %.17g %.17g\n' % v)
        for t in fs:
            f.write('f ' + ' '.join(str(i) for i in t) + '\n')

# (a) 5 % of the faces removed at random (holes everywhere).
rng = random.Random(15)
write(os.path.join(out, 'bunny_holes5.obj'), verts, [t for t in faces if rng.random() >= 0.05])
# (b) the top 15 % (of the height along y) cut away: one big opening.
ys = [v[1] for v in verts]
cut = max(ys) - 0.15 * (max(ys) - min(ys))
write(os.path.join(out, 'bunny_top15.obj'), verts,
      [t for t in faces if max(verts[i - 1][1] for i in t) <= cut])

# (c) open room: the unit box without its top, 40 x 40 quads per face, off the voxel lattice.
n, o = 40, (0.0123, 0.0071, 0.0037)
vs, fs, index = [], [], {}
def vid(p):
    k = tuple(round(c * n) for c in p)
    if k not in index:
        vs.append(tuple(p[i] + o[i] for i in range(3)))
        index[k] = len(vs)
    return index[k]
for axis in range(3):
    for side in (0, 1):
        if axis == 2 and side == 1:
            continue  # no top
        u, w = (axis + 1) % 3, (axis + 2) % 3
        for i in range(n):
            for j in range(n):
                q = []
                for (a, b) in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                    p = [0.0] * 3
                    p[axis] = float(side)
                    p[u], p[w] = a / n, b / n
                    q.append(vid(p))
                if side == 0:
                    q.reverse()  # outward normals
                fs.append(q)
write(os.path.join(out, 'room.obj'), vs, fs)

# (d) the star prism of tests/mesh_polygons.rs: 16-pointed star (radii 1, 0.5), each of its 32
# edges cut into 250 collinear pieces; caps at z = -0.3137 and 0.2863, offset (0.0123, 0.0071).
N, Z0, Z1, OFF = 8000, -0.3137, 0.2863, (0.0123, 0.0071)
cs = []
for k in range(32):
    a, r = math.pi * k / 16.0, (1.0 if k % 2 == 0 else 0.5)
    cs.append((r * math.cos(a) + OFF[0], r * math.sin(a) + OFF[1]))
per = N // 32
pts = []
for k in range(32):
    a, b = cs[k], cs[(k + 1) % 32]
    for j in range(per):
        t = j / per
        pts.append((a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t))
vs = [(p[0], p[1], z) for z in (Z0, Z1) for p in pts]
sides = [[i + 1, (i + 1) % N + 1, N + (i + 1) % N + 1, N + i + 1] for i in range(N)]
write(os.path.join(out, 'star.obj'), vs, [list(range(N, 0, -1)), list(range(N + 1, 2 * N + 1))] + sides)
# The same surface with its caps fanned from their centres (OFF, the star's centre).
vc = vs + [(OFF[0], OFF[1], Z0), (OFF[0], OFF[1], Z1)]
c0, c1 = 2 * N + 1, 2 * N + 2
fan = [[c0, (i + 1) % N + 1, i + 1] for i in range(N)] + [[c1, N + i + 1, N + (i + 1) % N + 1] for i in range(N)]
write(os.path.join(out, 'star_centre.obj'), vc, fan + sides)

# (e) the convex prism of tests/mesh_polygons.rs: the 8 000-corner circle (radius 1, offset OFF),
# same caps and side quads; and its centre fan for vdb_tool.
pts = [(math.cos(2 * math.pi * i / N) + OFF[0], math.sin(2 * math.pi * i / N) + OFF[1]) for i in range(N)]
vs = [(p[0], p[1], z) for z in (Z0, Z1) for p in pts]
write(os.path.join(out, 'circle.obj'), vs, [list(range(N, 0, -1)), list(range(N + 1, 2 * N + 1))] + sides)
vc = vs + [(OFF[0], OFF[1], Z0), (OFF[0], OFF[1], Z1)]
write(os.path.join(out, 'circle_centre.obj'), vc, fan + sides)
