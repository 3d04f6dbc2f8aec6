#!/usr/bin/env python
"""Generate low-poly visual meshes for the Panda arm and gripper (run once).

The outputs are committed to ``mv_bench/robots/assets/meshes/``; the package
never imports this script or its extra dependencies at runtime.

Source (robosuite 1.5.2, inside the installed package):

* arm links: ``robosuite/models/assets/robots/panda/robot.xml``; for each body
  ``link0`` ... ``link7`` all *visual* geoms (``group="1"``, the
  ``obj_meshes/linkN_vis/*.obj`` parts, 1-17 parts and materials per link) are
  read, in the order of the XML, and merged into one triangle soup in the
  link's body frame (none of these geoms has a pos/quat of its own);
* gripper: ``robosuite/models/assets/grippers/panda_gripper.xml``; the visual
  meshes ``meshes/panda_gripper/hand_vis.stl`` (geom ``hand_visual``) and
  ``meshes/panda_gripper/finger_vis.stl`` (geoms ``finger1_visual`` and
  ``finger2_visual``).

Why the visual meshes and not robosuite's collision STLs
(``robots/panda/meshes/*.stl``): the collision meshes are convex hulls (200-300
triangles each, except ``link1.stl`` with 12,516, i.e. no cheaper than the
visual one), so they lose the characteristic Panda silhouette (the concave
elbow/wrist and the flange).  Decimating the visual meshes to 600 triangles
per link gives fewer triangles than the hulls (5.5k vs 14.5k in total) while
keeping the shape.

Processing, per output mesh:

1. parse vertices (``v``) and triangles (``f``, first index of each
   ``v/vt/vn`` triple, negative indices supported) of every OBJ part; STL
   sources are read as binary STL;
2. weld duplicate vertices (robosuite's OBJ files repeat a position once per
   face corner) by rounding positions to ``WELD_DECIMALS`` decimals (1e-6 m)
   and ``np.unique``; drop degenerate triangles;
3. quadric-error decimation with ``fast_simplification.simplify`` (a wrapper of
   Sven Forstmann's Fast-Quadric-Mesh-Simplification; deterministic, no random
   state) to ``TARGET_TRIANGLES[name]`` triangles with ``agg=AGGRESSIVENESS``;
4. drop degenerate/duplicate triangles and unreferenced vertices again and
   write a binary STL (float32, face normals from the cross product, fixed
   80-byte header, attribute bytes 0), so reruns are byte-identical.

Vertex positions are *not* transformed: every output is in the same frame as
its source mesh, so it can replace the source mesh in the same geom
(same body, same geom ``pos``/``quat``).

Outputs (file -> robosuite body, geom transform to use):

* ``panda_link0.stl`` ... ``panda_link7.stl`` -> bodies ``link0`` ... ``link7``
  of robot.xml, identity geom pose;
* ``panda_hand.stl`` -> body ``right_gripper`` (the gripper root, attached to
  ``right_hand``), geom ``quat="0.707107 0 0 0.707107"``;
* ``panda_finger.stl`` -> bodies ``leftfinger`` (identity geom pose) and
  ``rightfinger`` (geom ``quat="0 0 0 1"``).

Dependencies (generator only): numpy, fast-simplification (``pip install
fast-simplification``; tested with 0.2.0).

Usage::

    .venv/bin/python scripts/make_lowpoly_meshes.py [--out DIR] [--check]

``--check`` regenerates into a temporary directory and verifies that the
committed files are byte-identical.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import struct
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(REPO_ROOT, "mv_bench", "robots", "assets", "meshes")

# Parameters -----------------------------------------------------------------
# Triangle budget per output mesh.  600 per arm link (a link spans ~5-20
# pixels at 64x48, and at 600 the silhouettes are still indistinguishable
# from the originals even at 512x384; below ~300 thin parts such as link5's
# side panel start to break up), fewer for the small hand and fingers.
# Total ~5.5k triangles vs ~134k for the original visual meshes.
TARGET_TRIANGLES = {
    "panda_link0": 600,
    "panda_link1": 600,
    "panda_link2": 600,
    "panda_link3": 600,
    "panda_link4": 600,
    "panda_link5": 600,
    "panda_link6": 600,
    "panda_link7": 600,
    "panda_hand": 400,
    "panda_finger": 150,
}
AGGRESSIVENESS = 7.0  # fast_simplification default
WELD_DECIMALS = 6  # weld vertices closer than ~1e-6 m (positions rounded)
STL_HEADER = b"mv_bench low-poly Panda mesh (scripts/make_lowpoly_meshes.py)".ljust(80, b" ")


def robosuite_assets_dir() -> str:
    """Path of robosuite's ``models/assets`` without importing robosuite
    (importing it prints warnings and pulls in many modules)."""
    import importlib.util

    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("robosuite is not installed in this interpreter")
    return os.path.join(list(spec.submodule_search_locations)[0], "models", "assets")


# Mesh I/O --------------------------------------------------------------------
def read_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    with open(path, "r") as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = []
                for tok in line.split()[1:]:
                    i = int(tok.split("/")[0])
                    idx.append(i - 1 if i > 0 else len(verts) + i)
                for k in range(1, len(idx) - 1):  # fan-triangulate polygons
                    faces.append([idx[0], idx[k], idx[k + 1]])
    return np.asarray(verts, np.float64), np.asarray(faces, np.int64).reshape(-1, 3)


def read_stl(path: str) -> tuple[np.ndarray, np.ndarray]:
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack_from("<I", data, 80)
    if 84 + 50 * n != len(data):
        raise ValueError(f"{path}: not a binary STL")
    rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                        count=n, offset=84)
    verts = rec["v"].reshape(-1, 3).astype(np.float64)
    return verts, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)


def write_stl(path: str, verts: np.ndarray, faces: np.ndarray) -> None:
    tri = verts[faces].astype(np.float32)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).astype(np.float64)
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = (nrm / np.where(ln > 0, ln, 1.0)).astype(np.float32)
    rec = np.zeros(len(faces), dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["n"] = nrm
    rec["v"] = tri
    with open(path, "wb") as f:
        f.write(STL_HEADER)
        f.write(struct.pack("<I", len(faces)))
        f.write(rec.tobytes())


# Mesh clean-up ----------------------------------------------------------------
def weld(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices, drop degenerate/duplicate triangles and
    unreferenced vertices.  Deterministic (np.unique sorts)."""
    key = np.round(verts, WELD_DECIMALS)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    f = inv[faces]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[ok]
    # remove exact duplicate triangles (same vertex set, same orientation)
    rot = np.argmin(f, axis=1)
    canon = np.stack([f[np.arange(len(f)), (rot + k) % 3] for k in range(3)], axis=1)
    _, first = np.unique(canon, axis=0, return_index=True)
    f = f[np.sort(first)]
    used, f = np.unique(f, return_inverse=True)
    return uniq[used], f.reshape(-1, 3)


def decimate(verts: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification

    if len(faces) <= target:
        return verts, faces
    v, f = fast_simplification.simplify(verts, faces.astype(np.int32), target_count=target,
                                        agg=AGGRESSIVENESS)
    return weld(np.asarray(v, np.float64), np.asarray(f, np.int64))


# Sources ----------------------------------------------------------------------
def arm_link_sources(assets: str) -> dict[str, list[str]]:
    """{'panda_linkN': [visual part files in XML order]} parsed from robot.xml."""
    robot_dir = os.path.join(assets, "robots", "panda")
    root = ET.parse(os.path.join(robot_dir, "robot.xml")).getroot()
    mesh_file = {m.get("name"): m.get("file") for m in root.iter("mesh")}
    out = {}
    for body in root.iter("body"):
        name = body.get("name", "")
        if not (name.startswith("link") and name[4:].isdigit()):
            continue
        files = []
        for g in body.findall("geom"):  # direct children only
            if g.get("group") != "1" or g.get("type") != "mesh":
                continue
            if g.get("pos") not in (None, "0 0 0") or g.get("quat") not in (None, "1 0 0 0"):
                raise ValueError(f"unexpected geom transform in {name}; frame would change")
            files.append(os.path.join(robot_dir, mesh_file[g.get("mesh")]))
        out[f"panda_{name}"] = files
    return out


def gripper_sources(assets: str) -> dict[str, list[str]]:
    d = os.path.join(assets, "grippers", "meshes", "panda_gripper")
    return {"panda_hand": [os.path.join(d, "hand_vis.stl")],
            "panda_finger": [os.path.join(d, "finger_vis.stl")]}


def load_merged(files: list[str]) -> tuple[np.ndarray, np.ndarray]:
    vs, fs, off = [], [], 0
    for p in files:
        v, f = read_obj(p) if p.endswith(".obj") else read_stl(p)
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return weld(np.concatenate(vs), np.concatenate(fs))


def generate(out_dir: str, verbose: bool = True) -> list[dict]:
    assets = robosuite_assets_dir()
    sources = {**arm_link_sources(assets), **gripper_sources(assets)}
    if sorted(sources) != sorted(TARGET_TRIANGLES):
        raise ValueError(f"unexpected sources: {sorted(sources)}")
    os.makedirs(out_dir, exist_ok=True)
    rows = []
    for name in TARGET_TRIANGLES:  # fixed order
        files = sources[name]
        v0, f0 = load_merged(files)
        v1, f1 = decimate(v0, f0, TARGET_TRIANGLES[name])
        path = os.path.join(out_dir, name + ".stl")
        write_stl(path, v1, f1)
        src_bytes = sum(os.path.getsize(p) for p in files)
        row = dict(name=name, parts=len(files), src_verts=len(v0), src_tris=len(f0),
                   src_bytes=src_bytes, verts=len(v1), tris=len(f1), bytes=os.path.getsize(path))
        rows.append(row)
        if verbose:
            print(f"{name:13s} parts={row['parts']:2d}  welded src: {row['src_verts']:6d} v "
                  f"{row['src_tris']:6d} tri {row['src_bytes']/1e3:8.1f} kB  ->  "
                  f"{row['verts']:5d} v {row['tris']:5d} tri {row['bytes']/1e3:6.1f} kB")
    if verbose:
        tot = lambda k: sum(r[k] for r in rows)  # noqa: E731
        print(f"{'total':13s}            welded src: {tot('src_verts'):6d} v {tot('src_tris'):6d} tri "
              f"{tot('src_bytes')/1e3:8.1f} kB  ->  {tot('verts'):5d} v {tot('tris'):5d} tri "
              f"{tot('bytes')/1e3:6.1f} kB")
    return rows


def _digest(d: str) -> dict[str, str]:
    return {n: hashlib.sha256(open(os.path.join(d, n + ".stl"), "rb").read()).hexdigest()
            for n in TARGET_TRIANGLES}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=DEFAULT_OUT, help="output directory (default: %(default)s)")
    ap.add_argument("--check", action="store_true",
                    help="regenerate into a temp dir and compare with --out byte for byte")
    args = ap.parse_args(argv)
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            generate(tmp, verbose=False)
            new, old = _digest(tmp), _digest(args.out)
        bad = [n for n in new if new[n] != old[n]]
        print("OK: committed meshes are up to date" if not bad else f"DIFFERENT: {bad}")
        return 1 if bad else 0
    generate(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
