#!/usr/bin/env python
"""Offscreen render speed of a Panda scene at 64x48 (RGB + depth), robosuite-free.

Builds one MuJoCo scene per variant with ``mujoco.MjModel.from_xml_string``:
a floor plane, a table box, a pedestal and a Panda arm + Panda gripper whose
kinematic chain (body pos/quat, joints) is copied from robosuite 1.5.2's
``robots/panda/robot.xml`` and ``grippers/panda_gripper.xml``.  Only the
robot's *visual* geometry differs between variants:

* ``original``  robosuite's visual meshes (OBJ parts with their materials,
                ``hand_vis.stl``, ``finger_vis.stl``); ~134k triangles;
* ``lowpoly``   ``mv_bench/robots/assets/meshes/panda_*.stl`` (one mesh per
                body, made by ``scripts/make_lowpoly_meshes.py``); ~8.8k tri;
* ``collision`` robosuite's collision STLs only (convex hulls); ~14.5k tri,
                12.5k of which are ``link1.stl``;
* ``empty``     no robot (floor, table, pedestal only): fixed cost.

Every frame = ``update_scene`` + RGB + depth of one 64x48 camera, measured
with ``mujoco.Renderer`` (two passes: RGB pass, then a depth pass with the
segmentation flags, exactly what ``Renderer`` does) unless stated otherwise.
``1-pass`` renders once and reads RGB and depth from the same frame
(``mjr_render`` + ``mjr_readPixels(rgb, depth)``), see :class:`OnePassRGBD`.

Baseline visual settings (the "fast" settings): ``shadowsize=0``,
``offsamples=0``, ``offwidth/offheight=64x48``, one directional light +
headlight, no reflectance, no skybox, no textures, floor plane with a 0.5 m
rendering grid (``size="3 3 0.5"``).  The second table varies
one setting at a time from that baseline.

Usage::

    MUJOCO_GL=egl .venv/bin/python benchmarks/render_speed.py [--quick]
        [--images /tmp/lowpoly_compare] [--only-images]

Timing: all configurations of a table are set up at once (one GL context
each) and run round-robin, ``--repeats`` rounds of ``--seconds`` s each
(after 10 warm-up frames).  Each cell prints ``A / B``: A = best wall-clock
frames/s over the rounds (other processes on a shared machine only ever slow
a round down), B = median frames per CPU-second used by this process (all
its threads; robust to contention; equals wall-clock fps for a single
thread, use ``LP_NUM_THREADS=0`` to rasterise in the calling thread).  All
numbers come from the same process, so they are comparable with each other;
llvmpipe uses all CPU cores (``LP_NUM_THREADS`` to pin it).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import xml.etree.ElementTree as ET

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOWPOLY_DIR = os.path.join(REPO_ROOT, "mv_bench", "robots", "assets", "meshes")
W, H = 64, 48

# Robosuite's initial joint configuration for the Panda (robots/panda_robot.py)
INIT_QPOS = [0.0, np.pi / 16.0, 0.0, -np.pi / 2.0 - np.pi / 3.0, 0.0, np.pi - 0.2, np.pi / 4]
FINGER_OPEN = 0.03  # of 0.04 max, per finger

# Colours of the low-poly variant (one rgba per body); a suggestion.  Adjacent
# links alternate light/mid grey so the joints stay readable, the hand is dark
# and each finger has its own saturated colour so the gripper opening (the
# gap between the two colours) is visible at 64x48.
LOWPOLY_RGBA = {
    "link0": "0.92 0.92 0.92 1", "link1": "0.92 0.92 0.92 1", "link2": "0.62 0.62 0.65 1",
    "link3": "0.92 0.92 0.92 1", "link4": "0.62 0.62 0.65 1", "link5": "0.92 0.92 0.92 1",
    "link6": "0.62 0.62 0.65 1", "link7": "0.92 0.92 0.92 1", "hand": "0.15 0.15 0.17 1",
    "leftfinger": "1.0 0.45 0.05 1", "rightfinger": "0.05 0.55 1.0 1",
}


def robosuite_assets_dir() -> str:
    import importlib.util

    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("robosuite is not installed (needed for the original/collision meshes)")
    return os.path.join(list(spec.submodule_search_locations)[0], "models", "assets")


# ---------------------------------------------------------------------------
# Robot geometry per variant: {body: [(mesh_name, file, geom_attrs, rgba)]}
# ---------------------------------------------------------------------------
ARM_BODIES = [f"link{i}" for i in range(8)]


def original_geoms(assets: str):
    """Visual geoms exactly as robosuite's robot.xml / panda_gripper.xml."""
    robot_dir = os.path.join(assets, "robots", "panda")
    root = ET.parse(os.path.join(robot_dir, "robot.xml")).getroot()
    files = {m.get("name"): os.path.join(robot_dir, m.get("file")) for m in root.iter("mesh")}
    mats = {m.get("name"): m.get("rgba") for m in root.iter("material")}
    out = {}
    for body in root.iter("body"):
        if body.get("name") in ARM_BODIES:
            out[body.get("name")] = [
                (g.get("mesh"), files[g.get("mesh")], "", mats[g.get("material")])
                for g in body.findall("geom") if g.get("group") == "1"]
    g = os.path.join(assets, "grippers", "meshes", "panda_gripper")
    out["hand"] = [("hand_vis", os.path.join(g, "hand_vis.stl"), 'quat="0.707107 0 0 0.707107"', "1 1 1 1")]
    out["leftfinger"] = [("finger_vis", os.path.join(g, "finger_vis.stl"), "", "0.499 0.499 0.499 1")]
    out["rightfinger"] = [("finger_vis", os.path.join(g, "finger_vis.stl"), 'quat="0 0 0 1"', "0.499 0.499 0.499 1")]
    return out


def lowpoly_geoms(mesh_dir: str = LOWPOLY_DIR):
    out = {b: [(f"panda_{b}", os.path.join(mesh_dir, f"panda_{b}.stl"), "", LOWPOLY_RGBA[b])]
           for b in ARM_BODIES}
    out["hand"] = [("panda_hand", os.path.join(mesh_dir, "panda_hand.stl"),
                    'quat="0.707107 0 0 0.707107"', LOWPOLY_RGBA["hand"])]
    f = os.path.join(mesh_dir, "panda_finger.stl")
    out["leftfinger"] = [("panda_finger", f, "", LOWPOLY_RGBA["leftfinger"])]
    out["rightfinger"] = [("panda_finger", f, 'quat="0 0 0 1"', LOWPOLY_RGBA["rightfinger"])]
    return out


def collision_geoms(assets: str):
    d = os.path.join(assets, "robots", "panda", "meshes")
    out = {b: [(f"{b}_col", os.path.join(d, f"{b}.stl"), "", LOWPOLY_RGBA[b])] for b in ARM_BODIES}
    g = os.path.join(assets, "grippers", "meshes", "panda_gripper")
    out["hand"] = [("hand_col", os.path.join(g, "hand.stl"), 'quat="0.707107 0 0 0.707107"', LOWPOLY_RGBA["hand"])]
    out["leftfinger"] = [("finger_col", os.path.join(g, "finger.stl"), "", LOWPOLY_RGBA["leftfinger"])]
    out["rightfinger"] = [("finger_col", os.path.join(g, "finger.stl"), 'quat="0 0 0 1"', LOWPOLY_RGBA["rightfinger"])]
    return out


# ---------------------------------------------------------------------------
# Scene XML
# ---------------------------------------------------------------------------
# (body, pos, quat, joint) along the chain, from robosuite's robot.xml and
# panda_gripper.xml ("right_hand" is robosuite's gripper mount body,
# "right_gripper" the gripper root, which holds the hand mesh).
CHAIN = [
    ("link0", "0 0 0", "1 0 0 0", None),
    ("link1", "0 0 0.333", "1 0 0 0", 'axis="0 0 1" range="-2.8973 2.8973"'),
    ("link2", "0 0 0", "0.707107 -0.707107 0 0", 'axis="0 0 1" range="-1.7628 1.7628"'),
    ("link3", "0 -0.316 0", "0.707107 0.707107 0 0", 'axis="0 0 1" range="-2.8973 2.8973"'),
    ("link4", "0.0825 0 0", "0.707107 0.707107 0 0", 'axis="0 0 1" range="-3.0718 -0.0698"'),
    ("link5", "-0.0825 0.384 0", "0.707107 -0.707107 0 0", 'axis="0 0 1" range="-2.8973 2.8973"'),
    ("link6", "0 0 0", "0.707107 0.707107 0 0", 'axis="0 0 1" range="-0.0175 3.7525"'),
    ("link7", "0.088 0 0", "0.707107 0.707107 0 0", 'axis="0 0 1" range="-2.8973 2.8973"'),
    ("right_hand", "0 0 0.1065", "0.924 0 0 -0.383", None),
    ("hand", "0 0 0", "0.707107 0 0 -0.707107", None),  # = robosuite's right_gripper
]
FINGERS = [
    ("leftfinger", "0 0 0.0524", "0.707107 0 0 0.707107", 'type="slide" axis="0 1 0" range="0 0.04"'),
    ("rightfinger", "0 0 0.0524", "0.707107 0 0 0.707107", 'type="slide" axis="0 1 0" range="-0.04 0"'),
]
ROBOT_BASE_POS = "-0.56 0 0.8"  # on the pedestal, at the table's edge

# Default camera: front-right, looking at the arm and the table.
CAM_POS = np.array([0.55, 0.75, 1.6])
CAM_TARGET = np.array([-0.3, 0.0, 1.05])


def lookat_xyaxes(pos, target, up=(0, 0, 1)) -> str:
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return " ".join(f"{v:.6f}" for v in (*x, *y))


def build_xml(geoms, *, shadowsize=0, offsamples=0, offsize=(W, H), reflectance=0.0,
              skybox=False, textures=False, nlights=1, headlight=True, castshadow=None,
              floor_size=3.0, floor_spacing=0.5, floor_box=False,
              cam_pos=CAM_POS, cam_target=CAM_TARGET, fovy=45) -> str:
    """MJCF string of the benchmark scene.  ``geoms`` is None (empty scene) or a
    dict body -> [(mesh_name, file, extra_attrs, rgba)].  The floor is a plane
    of half-size ``floor_size`` (0: infinite) whose third size parameter, the
    rendering grid spacing, is ``floor_spacing`` (MuJoCo draws a plane as a
    grid of quads whose count grows with (size/spacing)^2; an infinite plane
    is drawn out to zfar), or a thin box if ``floor_box``."""
    castshadow = shadowsize > 0 if castshadow is None else castshadow
    meshes = {}
    for lst in (geoms or {}).values():
        for name, f, _, _ in lst:
            meshes[name] = f
    asset = [f'<mesh name="{n}" file="{f}"/>' for n, f in meshes.items()]
    floor_mat = f'<material name="floor" rgba="0.45 0.42 0.38 1" reflectance="{reflectance}"'
    if textures:
        asset.append('<texture name="grid" type="2d" builtin="checker" rgb1=".5 .45 .4" '
                     'rgb2=".35 .3 .25" width="512" height="512"/>')
        asset.append('<texture name="wood" type="2d" builtin="flat" rgb1=".6 .45 .3" '
                     'rgb2=".5 .35 .25" mark="random" random="0.1" width="256" height="256"/>')
        floor_mat += ' texture="grid" texrepeat="4 4"'
        table_mat = '<material name="table" texture="wood"/>'
    else:
        table_mat = '<material name="table" rgba="0.55 0.4 0.28 1"/>'
    asset += [floor_mat + "/>", table_mat]
    if skybox:
        asset.append('<texture type="skybox" builtin="gradient" rgb1=".4 .6 .8" rgb2="0 0 0" '
                     'width="512" height="3072"/>')

    def body_xml(name, pos, quat, joint, inner):
        j = f'<joint name="j_{name}" {joint} damping="1"/>' if joint else ""
        gs = "".join(f'<geom type="mesh" mesh="{m}" {a} rgba="{c}" contype="0" conaffinity="0"/>'
                     for m, _, a, c in (geoms or {}).get(name, []))
        return (f'<body name="{name}" pos="{pos}" quat="{quat}">'
                f'<inertial pos="0 0 0" mass="0.5" diaginertia="0.01 0.01 0.01"/>{j}{gs}{inner}</body>')

    robot = ""
    if geoms is not None:
        inner = "".join(body_xml(*f, "") for f in FINGERS)
        for link in reversed(CHAIN):
            inner = body_xml(*link, inner)
        robot = f'<body name="base" pos="{ROBOT_BASE_POS}">{inner}</body>'

    lights = []
    dirs = ["0.3 -0.3 -1", "-0.5 0.4 -1", "0.6 0.6 -1"]
    for i in range(nlights):
        lights.append(f'<light name="l{i}" pos="0 0 3" dir="{dirs[i % 3]}" directional="true" '
                      f'diffuse="0.6 0.6 0.6" castshadow="{str(castshadow).lower()}"/>')
    hl = ('<headlight ambient="0.3 0.3 0.3" diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>'
          if headlight else '<headlight active="0" ambient="0.3 0.3 0.3"/>')
    if floor_box:
        floor = f'<geom name="floor" type="box" pos="0 0 -0.05" size="{floor_size} {floor_size} 0.05" material="floor"/>'
    else:
        floor = f'<geom name="floor" type="plane" size="{floor_size} {floor_size} {floor_spacing}" material="floor"/>'
    return f"""<mujoco model="panda_render_bench">
  <compiler angle="radian"/>
  <visual>
    <global offwidth="{offsize[0]}" offheight="{offsize[1]}"/>
    <quality shadowsize="{shadowsize}" offsamples="{offsamples}"/>
    {hl}
    <map znear="0.01" zfar="50"/>
  </visual>
  <asset>{''.join(asset)}</asset>
  <worldbody>
    {''.join(lights)}
    {floor}
    <geom name="table" type="box" pos="0 0 0.4" size="0.4 0.6 0.4" material="table"/>
    <geom name="pedestal" type="box" pos="-0.56 0 0.4" size="0.12 0.12 0.4" rgba="0.2 0.2 0.22 1"/>
    <geom name="cube" type="box" pos="0.05 0.05 0.825" size="0.025 0.025 0.025" rgba="0.8 0.1 0.1 1"/>
    <camera name="cam" pos="{' '.join(map(str, cam_pos))}" xyaxes="{lookat_xyaxes(cam_pos, cam_target)}" fovy="{fovy}"/>
    {robot}
  </worldbody>
</mujoco>"""


def make_data(model, finger=FINGER_OPEN):
    data = mujoco.MjData(model)
    for i, q in enumerate(INIT_QPOS):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"j_link{i + 1}")
        if jid >= 0:
            data.qpos[model.jnt_qposadr[jid]] = q
    for name, q in (("j_leftfinger", finger), ("j_rightfinger", -finger)):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0:
            data.qpos[model.jnt_qposadr[jid]] = q
    mujoco.mj_forward(model, data)
    return data


class OnePassRGBD:
    """RGB and metric depth from a single ``mjr_render`` (``mujoco.Renderer``
    renders twice: once for RGB and once, with segmentation flags, for depth).
    The depth conversion is the one in ``mujoco/renderer.py``."""

    def __init__(self, model, height=H, width=W, camera="cam"):
        self.model = model
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        self.con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self.scene = mujoco.MjvScene(model, maxgeom=1000)
        self.opt = mujoco.MjvOption()
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.rgb = np.empty((height, width, 3), np.uint8)
        self.depth = np.empty((height, width), np.float32)
        ext = model.stat.extent
        znear, zfar = np.float32(model.vis.map.znear * ext), np.float32(model.vis.map.zfar * ext)
        c = -(zfar + znear) / (zfar - znear)
        d = -(np.float32(2) * zfar * znear) / (zfar - znear)
        self.c, self.d = float(np.float32(-0.5) * c - np.float32(0.5)), float(np.float32(-0.5) * d)

    def render(self, data):
        self.gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self.opt, None, self.cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(self.rect, self.scene, self.con)
        mujoco.mjr_readPixels(self.rgb, self.depth, self.rect, self.con)
        depth = (self.d / (self.depth.astype(np.float64) + self.c)).astype(np.float32)
        return self.rgb[::-1].copy(), depth[::-1].copy()

    def close(self):
        self.con.free()
        self.gl.free()


# ---------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------
class Job:
    """One timed configuration.  mode: 'rgbd' (mujoco.Renderer: RGB pass +
    depth pass, what ``Renderer`` needs for RGB-D), 'rgb' / 'depth' (one
    Renderer pass), '1pass' (:class:`OnePassRGBD`), 'update' (only
    ``mjv_updateScene``)."""

    def __init__(self, xml, mode="rgbd", scene_flags=None):
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = make_data(self.model)
        self.mode = mode
        self.rates, self.cpu_rates = [], []
        if mode == "1pass":
            self.r = OnePassRGBD(self.model)
            for k, v in (scene_flags or {}).items():
                self.r.scene.flags[k] = v
            self.step = lambda: self.r.render(self.data)
            return
        self.r = mujoco.Renderer(self.model, H, W)
        for k, v in (scene_flags or {}).items():
            self.r.scene.flags[k] = v
        self.step = self._renderer_step

    def _renderer_step(self):
        r = self.r
        r.update_scene(self.data, camera="cam")
        if self.mode in ("rgb", "rgbd"):
            r.render()
        if self.mode in ("depth", "rgbd"):
            r.enable_depth_rendering()
            r.render()
            r.disable_depth_rendering()

    def run(self, seconds):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            self.step()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= seconds and n >= 5:
                break
        self.rates.append(n / dt)
        self.cpu_rates.append(n / max(time.process_time() - c0, 1e-9))

    def close(self):
        self.r.close()


def run_jobs(jobs, seconds, repeats, warmup=10):
    """Round-robin: every job runs ``seconds`` per round, ``repeats`` rounds,
    so slow drifts of the machine load hit all configurations alike."""
    for j in jobs:
        for _ in range(warmup):
            j.step()
    for _ in range(repeats):
        for j in jobs:
            j.run(seconds)
    return [(max(j.rates), statistics.median(j.cpu_rates)) for j in jobs]


def fmt(rate):
    best, cpu = rate
    return f"{best:5.0f} /{cpu:5.0f}"


def count_tris(geoms):
    if geoms is None:
        return 0, 0
    xml = build_xml(geoms)
    m = mujoco.MjModel.from_xml_string(xml)
    tot_v = tot_f = 0
    for g in range(m.ngeom):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mid = m.geom_dataid[g]
            tot_v += m.mesh_vertnum[mid]
            tot_f += m.mesh_facenum[mid]
    return int(tot_v), int(tot_f)


# ---------------------------------------------------------------------------
# Images
# ---------------------------------------------------------------------------
def save_images(out_dir, variants):
    from PIL import Image

    os.makedirs(out_dir, exist_ok=True)
    for name, geoms in variants.items():
        for (w, h, tag) in ((W, H, "64x48"), (256, 192, "256x192_native")):
            xml = build_xml(geoms, offsize=(max(w, W), max(h, H)))
            model = mujoco.MjModel.from_xml_string(xml)
            data = make_data(model)
            with mujoco.Renderer(model, h, w) as r:
                r.update_scene(data, camera="cam")
                rgb = r.render()
                r.enable_depth_rendering()
                depth = r.render()
            Image.fromarray(rgb).save(os.path.join(out_dir, f"{name}_{tag}.png"))
            if tag == "64x48":
                Image.fromarray(rgb).resize((256, 192), Image.NEAREST).save(
                    os.path.join(out_dir, f"{name}_64x48_upscaled.png"))
                dn = np.clip((depth - 0.5) / (3.0 - 0.5), 0, 1)
                Image.fromarray((255 * (1 - dn)).astype(np.uint8)).resize((256, 192), Image.NEAREST).save(
                    os.path.join(out_dir, f"{name}_depth_64x48_upscaled.png"))
        # gripper closed, to check that the gripper state is visible
        model = mujoco.MjModel.from_xml_string(build_xml(geoms))
        with mujoco.Renderer(model, H, W) as r:
            r.update_scene(make_data(model, finger=0.0), camera="cam")
            Image.fromarray(r.render()).resize((256, 192), Image.NEAREST).save(
                os.path.join(out_dir, f"{name}_closed_64x48_upscaled.png"))
    # sheet: rows = 64x48 upscaled (open), 64x48 upscaled (closed), native 256x192
    names = list(variants)
    sheet = Image.new("RGB", (256 * len(names), 192 * 3))
    for i, n in enumerate(names):
        for j, tag in enumerate(("64x48_upscaled", "closed_64x48_upscaled", "256x192_native")):
            sheet.paste(Image.open(os.path.join(out_dir, f"{n}_{tag}.png")), (256 * i, 192 * j))
    sheet.save(os.path.join(out_dir, "compare_sheet.png"))
    print(f"images written to {out_dir}: " + ", ".join(sorted(os.listdir(out_dir))))


# ---------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="seconds per timing round")
    ap.add_argument("--repeats", type=int, default=7, help="number of round-robin rounds")
    ap.add_argument("--quick", action="store_true", help="0.3 s x 1 repeat per configuration")
    ap.add_argument("--images", default=None, help="also save comparison PNGs into this directory")
    ap.add_argument("--only-images", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.seconds, args.repeats = 0.3, 1

    assets = robosuite_assets_dir()
    variants = {"original": original_geoms(assets), "lowpoly": lowpoly_geoms(),
                "collision": collision_geoms(assets), "empty": None}
    if args.images:
        save_images(args.images, {k: v for k, v in variants.items() if k != "empty"})
        if args.only_images:
            return 0

    print(f"mujoco {mujoco.__version__}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}, {W}x{H}, "
          f"{os.cpu_count()} CPUs, LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')}; {args.repeats} interleaved "
          f"rounds of {args.seconds:.1f}s per config")
    print("cells: 'A / B' = best wall-clock frames/s / median frames per CPU-second of this process")

    try:  # which OpenGL implementation renders (expect "llvmpipe" on CPU)
        from OpenGL import GL

        with mujoco.Renderer(mujoco.MjModel.from_xml_string(build_xml(None)), H, W) as r:
            r._gl_context.make_current()
            print("GL_RENDERER:", GL.glGetString(GL.GL_RENDERER).decode())
    except Exception as e:  # pragma: no cover - informational only
        print("GL_RENDERER: unknown", e)

    # Table 1: variants x modes at the fast baseline settings --------------
    modes = [("rgbd", "RGB+D Renderer"), ("rgb", "RGB only"), ("depth", "depth only"),
             ("1pass", "RGB+D 1-pass"), ("update", "update_scene")]
    jobs = {(v, m): Job(build_xml(g), m) for v, g in variants.items() for m, _ in modes}
    res = dict(zip(jobs, run_jobs(list(jobs.values()), args.seconds, args.repeats)))
    for j in jobs.values():
        j.close()
    print("\n[1] baseline settings: shadowsize=0 offsamples=0 offwidth/height=64x48, 1 light + headlight,"
          " no reflectance/skybox/textures, floor grid 0.5")
    print(f"{'variant':10s} {'verts':>6s} {'tris':>6s} | " + " ".join(f"{t:>14s}" for _, t in modes))
    for v, g in variants.items():
        nv, nf = count_tris(g)
        print(f"{v:10s} {nv:6d} {nf:6d} | " + " ".join(f"{fmt(res[v, m]):>14s}" for m, _ in modes))

    # Table 2: one setting at a time (RGB+D via Renderer) --------------------
    R = mujoco.mjtRndFlag
    settings = [
        ("baseline (fast settings)", {}, {}),
        ("shadows: shadowsize=4096 (default), castshadow", dict(shadowsize=4096), {}),
        ("shadows: shadowsize=1024, castshadow", dict(shadowsize=1024), {}),
        ("shadows: shadowsize=4096, mjRND_SHADOW off", dict(shadowsize=4096), {R.mjRND_SHADOW: 0}),
        ("multisampling: offsamples=4 (default)", dict(offsamples=4), {}),
        ("offwidth/offheight=640x480 (default)", dict(offsize=(640, 480)), {}),
        ("offwidth/offheight=640x480 + offsamples=4", dict(offsize=(640, 480), offsamples=4), {}),
        ("offwidth/offheight=1920x1080", dict(offsize=(1920, 1080)), {}),
        ("floor reflectance=0.01 (robosuite floor)", dict(reflectance=0.01), {}),
        ("floor reflectance=0.01, mjRND_REFLECTION off", dict(reflectance=0.01), {R.mjRND_REFLECTION: 0}),
        ("skybox texture", dict(skybox=True), {}),
        ("textures on floor/table", dict(textures=True), {}),
        ("3 lights (no shadows)", dict(nlights=3), {}),
        ("headlight only (0 lights)", dict(nlights=0), {}),
        ("mjRND_HAZE off", {}, {R.mjRND_HAZE: 0}),
        ("floor plane grid spacing 0.05 (3rd size; baseline 0.5)", dict(floor_spacing=0.05), {}),
        ("floor plane grid spacing 0.125 (robosuite arenas)", dict(floor_spacing=0.125), {}),
        ("floor: infinite plane (size 0 0 0.5)", dict(floor_size=0), {}),
        ("floor: box instead of plane", dict(floor_box=True), {}),
        ("collision meshes drawn too (group 0 visible, robosuite green)", dict(extra="collision"), {}),
        ("collision meshes present but in group 3 (hidden by default)", dict(extra="collision3"), {}),
        ("mujoco defaults: shadows 4096 + offsamples 4 + 640x480", dict(shadowsize=4096, offsamples=4,
                                                                       offsize=(640, 480)), {}),
        ("robosuite-like: defaults + 2 lights + refl 0.01 + sky + tex + grid .125",
         dict(shadowsize=4096, offsamples=4, offsize=(640, 480), nlights=2, reflectance=0.01,
              skybox=True, textures=True, floor_spacing=0.125), {}),
    ]
    cols = ["lowpoly", "original"]
    def with_extra(c, extra):
        if extra is None:
            return variants[c]
        grp = ' group="3"' if extra == "collision3" else ""
        return {b: lst + [(n, f, a + grp, "0 0.5 0 1") for n, f, a, _ in variants["collision"][b]]
                for b, lst in variants[c].items()}

    jobs = {}
    for label, xkw, flags in settings:
        xkw = dict(xkw)
        extra = xkw.pop("extra", None)
        for c in cols:
            jobs[label, c] = Job(build_xml(with_extra(c, extra), **xkw), "rgbd", scene_flags=flags)
    res = dict(zip(jobs, run_jobs(list(jobs.values()), args.seconds, args.repeats)))
    for j in jobs.values():
        j.close()
    print("\n[2] one setting changed from the baseline; frames/s for RGB + depth (mujoco.Renderer, 2 passes)")
    print(f"{'setting':68s} " + " ".join(f"{c:>12s}" for c in cols))
    for label, _, _ in settings:
        print(f"{label:68s} " + " ".join(f"{fmt(res[label, c]):>12s}" for c in cols))

    # Check that the 1-pass depth equals the Renderer's depth pass ----------
    model = mujoco.MjModel.from_xml_string(build_xml(variants["lowpoly"]))
    data = make_data(model)
    r1 = OnePassRGBD(model)
    rgb1, d1 = r1.render(data)
    r1.close()
    with mujoco.Renderer(model, H, W) as r:
        r.update_scene(data, camera="cam")
        rgb2 = r.render()
        r.enable_depth_rendering()
        d2 = r.render()
    print(f"\n1-pass vs Renderer: max |depth diff| = {np.abs(d1 - d2).max():.2e} m, "
          f"max |rgb diff| = {np.abs(rgb1.astype(int) - rgb2.astype(int)).max()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
