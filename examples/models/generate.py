#!/usr/bin/env python3
"""Generates the bundled example models (ours, AGPL-3.0-or-later like the rest of moldcell).

  trefoil.stl          a trefoil-knot tube, 72 mm, genus 1: a knot cannot be cast in a plain
                       two-part mold, which is what the planner's additional membranes are for.
  trefoil_damaged.stl  the same knot with the defects real downloads have: a hole (3 faces
                       missing), 40 faces wound the wrong way and a duplicated face, for the
                       `moldcell repair` demo.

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


if __name__ == "__main__":
    main()
