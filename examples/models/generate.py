#!/usr/bin/env python3
"""Generates the bundled example models (ours, AGPL-3.0-or-later like the rest of moldcell).

  trefoil.stl          a trefoil-knot tube, 72 mm, genus 1: a knot cannot be cast in a plain
                       two-part mold, which is what the planner's additional membranes are for.
  trefoil_damaged.stl  the same knot with the defects real downloads have: a hole (3 faces
                       missing), 40 faces wound the wrong way and a duplicated face, for the
                       `moldcell repair` demo.
  metamold_fins.stl    a metamold-like part for the slicer benchmark: an 80 x 60 mm plate
                       6 mm thick carrying a smooth positive (two domes joined by a saddle,
                       up to 30 mm) and three 1.2 mm fins 22 mm tall along wavy curves, the
                       thickened membranes a metamold has. Built as a height field, so it is
                       closed and manifold by construction.

Deterministic; pure Python 3. Run: python3 examples/models/generate.py
"""
import math
import os
import struct

SEGMENTS, SIDES = 180, 24
SCALE, RADIUS = 12.0, 4.5


def centre(t):
    return (SCALE * (math.sin(t) + 2 * math.sin(2 * t)),
            SCALE * (math.cos(t) - 2 * math.cos(2 * t)),
            SCALE * -math.sin(3 * t))


def sub(a, b): return (a[0] - b[0], a[1] - b[1], a[2] - b[2])
def add(a, b): return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
def mul(a, s): return (a[0] * s, a[1] * s, a[2] * s)
def dot(a, b): return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
def cross(a, b): return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
def unit(a): return mul(a, 1.0 / math.sqrt(dot(a, a)))


def knot():
    ts = [2 * math.pi * i / SEGMENTS for i in range(SEGMENTS)]
    pts = [centre(t) for t in ts]
    tangents = [unit(sub(pts[(i + 1) % SEGMENTS], pts[i - 1])) for i in range(SEGMENTS)]
    # Rotation-minimising frame by parallel transport; the closing twist is spread evenly.
    normal = unit(cross(tangents[0], (0.0, 0.0, 1.0)))
    normals = [normal]
    for i in range(1, SEGMENTS + 1):
        t = tangents[i % SEGMENTS]
        n = sub(normals[-1], mul(t, dot(normals[-1], t)))
        normals.append(unit(n))
    end, start = normals[SEGMENTS], normals[0]
    twist = math.atan2(dot(cross(end, start), tangents[0]), dot(end, start))
    verts = []
    for i in range(SEGMENTS):
        t = tangents[i]
        n0 = normals[i]
        b0 = cross(t, n0)
        a = twist * i / SEGMENTS
        n = add(mul(n0, math.cos(a)), mul(b0, math.sin(a)))
        b = cross(t, n)
        for j in range(SIDES):
            phi = 2 * math.pi * j / SIDES
            verts.append(add(pts[i], add(mul(n, RADIUS * math.cos(phi)), mul(b, RADIUS * math.sin(phi)))))
    faces = []
    for i in range(SEGMENTS):
        for j in range(SIDES):
            a = i * SIDES + j
            b = i * SIDES + (j + 1) % SIDES
            c = ((i + 1) % SEGMENTS) * SIDES + j
            d = ((i + 1) % SEGMENTS) * SIDES + (j + 1) % SIDES
            faces.append((a, c, b))
            faces.append((b, c, d))
    return verts, faces


def write_stl(path, verts, faces):
    with open(path, "wb") as f:
        f.write(b"moldcell example model".ljust(80, b"\0"))
        f.write(struct.pack("<I", len(faces)))
        for tri in faces:
            p = [verts[k] for k in tri]
            n = cross(sub(p[1], p[0]), sub(p[2], p[0]))
            length = math.sqrt(dot(n, n)) or 1.0
            f.write(struct.pack("<3f", *(c / length for c in n)))
            for q in p:
                f.write(struct.pack("<3f", *q))
            f.write(b"\0\0")


def metamold(cell=0.5):
    """The height field z = f(x, y) over [0, 80] x [0, 60] on a grid of `cell` mm, closed by side
    walls and a flat bottom at z = 0."""
    nx, ny = int(round(80 / cell)), int(round(60 / cell))

    def height(x, y):
        z = 6.0
        dome = 24 * math.exp(-((x - 28) ** 2 + (y - 30) ** 2) / 180) + \
            20 * math.exp(-((x - 54) ** 2 + (y - 30) ** 2) / 150)
        z += dome
        for k, y0 in enumerate((12.0, 30.0, 48.0)):
            yc = y0 + 3 * math.sin(x / 9 + k)
            d = abs(y - yc)
            # A 1.2 mm fin with sides sloping over a quarter millimetre.
            if d < 0.6:
                z = max(z, 28.0)
            elif d < 0.85:
                z = max(z, 28.0 - (d - 0.6) / 0.25 * (28.0 - 6.0))
        return z

    verts, faces = [], []
    for j in range(ny + 1):
        for i in range(nx + 1):
            verts.append((i * cell, j * cell, height(i * cell, j * cell)))
    top = lambda i, j: j * (nx + 1) + i
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = top(i, j), top(i + 1, j), top(i + 1, j + 1), top(i, j + 1)
            faces += [(a, b, c), (a, c, d)]
    # Bottom corners and the walls around the edge of the field.
    base = len(verts)
    ring = [top(i, 0) for i in range(nx)] + [top(nx, j) for j in range(ny)] + \
        [top(i, ny) for i in range(nx, 0, -1)] + [top(0, j) for j in range(ny, 0, -1)]
    for k in ring:
        x, y, _ = verts[k]
        verts.append((x, y, 0.0))
    n = len(ring)
    for k in range(n):
        a, b = ring[k], ring[(k + 1) % n]
        a0, b0 = base + k, base + (k + 1) % n
        faces += [(a, a0, b0), (a, b0, b)]
    centre_bottom = len(verts)
    verts.append((40.0, 30.0, 0.0))
    for k in range(n):
        faces.append((centre_bottom, base + (k + 1) % n, base + k))
    return verts, faces


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    verts, faces = knot()
    # Outward orientation check: the signed volume must be positive.
    vol = sum(dot(verts[a], cross(verts[b], verts[c])) for a, b, c in faces) / 6
    if vol < 0:
        faces = [(a, c, b) for a, b, c in faces]
    write_stl(os.path.join(here, "trefoil.stl"), verts, faces)
    damaged = list(faces)
    del damaged[1000:1003]
    for k in range(2000, 2080, 2):
        a, b, c = damaged[k]
        damaged[k] = (a, c, b)
    damaged.append(damaged[500])
    write_stl(os.path.join(here, "trefoil_damaged.stl"), verts, damaged)
    verts, faces = metamold()
    vol = sum(dot(verts[a], cross(verts[b], verts[c])) for a, b, c in faces) / 6
    if vol < 0:
        faces = [(a, c, b) for a, b, c in faces]
    write_stl(os.path.join(here, "metamold_fins.stl"), verts, faces)


if __name__ == "__main__":
    main()
