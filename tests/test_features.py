"""Tests for ``mv-bench analyze-features`` (mv_bench.analysis): keypoints to pixels,
reprojection through real depth renders (online and from a dataset's records), the
segmentation labels, the spread maths, feature selection, the per-member keypoint reader
and the command end to end on tiny checkpoints trained here.

The checkpoints: 6 short MVDoor multiview demos of a scripted reach to the handle,
trained for 1 epoch as a 2-member ensemble (pi_m) and as a single policy (pi_f), so that
both the batched-ensemble and the plain-network paths run.
"""
import json
import os

import h5py
import mujoco
import numpy as np
import pytest
import torch

from demo_helpers import write_reach_dataset
from mv_bench.analysis import feature_frames as FF
from mv_bench.analysis import feature_recording as FR
from mv_bench.analysis import features as FT
from mv_bench.analysis import geometry as geo
from mv_bench.robots import camera as cam
from mv_bench.robots import mv_panda
from mv_bench.tasks import make_env
from mv_bench.tasks.labels import LABEL_ELSEWHERE, LABEL_GRIPPER, LABEL_OBJECT
from mv_bench.training import encoder as E

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(REPO_ROOT, "configs", "bc_quick.json")
DEMOS, STEPS = 6, 12
#: box and plane geoms of the door scene: flat faces, where reprojection must be exact
FLAT_GEOMS = ("floor", "wall_front_visual", "wall_right_visual", "door_panel_visual", "cabinet_top_visual",
              "cabinet_left_visual", "cabinet_plinth_visual", "mobilebase0_chassis_vis", "mobilebase0_mast_vis")


# --------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def door_env():
    env = make_env("door", view="multiview", seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def lift_env():
    env = make_env("lift", view="multiview", seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def door_dataset(tmp_path_factory):
    """6 MVDoor multiview demos of 12 steps: a proportional reach to the handle, closing
    the gripper within 4 cm of it."""
    return write_reach_dataset(
        str(tmp_path_factory.mktemp("features_data") / "door.hdf5"), DEMOS, STEPS, counts=[DEMOS], saturate=True,
        target_B=lambda expert, obs: expert.to_base(obs["handle_pos"]) + np.array([0.0, 0.0, 0.03]),
        gripper=lambda obs, target: 1.0 if np.linalg.norm(target - obs["robot0_base_to_eef_pos"]) < 0.04 else -1.0)


@pytest.fixture(scope="module")
def checkpoints(door_dataset, tmp_path_factory):
    """(pi_m: 2-member ensemble, pi_f: single policy), bc_quick for 1 epoch."""
    from mv_bench.training import train as T

    root = tmp_path_factory.mktemp("features_runs")
    with open(QUICK) as f:
        config = json.load(f)
    config["train"]["num_epochs"] = 1
    config_path = str(root / "bc_1epoch.json")
    with open(config_path, "w") as f:
        json.dump(config, f)
    paths = []
    for name, members, seed in (("pi_m", 2, 0), ("pi_f", 1, 1)):
        out = str(root / name)
        assert T.main(["--config", config_path, "--dataset", door_dataset, "--demos", str(DEMOS), "--ensemble",
                       str(members), "--seed", str(seed), "--output", out, "--device", "cpu"]) == 0
        paths.append(os.path.join(out, "model_best.pth"))
    return tuple(paths)


def ray_cast(env, T_WC, K, uv):
    """First visual-geom surface point along the camera ray through pixel ``uv``: (point
    in W or None, geom id). The camera's own housing is excluded."""
    m, d = env.sim.model._model, env.sim.data._data
    ray = T_WC[:3, :3] @ np.linalg.solve(K, [uv[0], uv[1], 1.0])
    ray /= np.linalg.norm(ray)
    geom = np.zeros(1, np.int32)
    visual_only = np.array([0, 1, 0, 0, 0, 0], np.uint8)
    dist = mujoco.mj_ray(m, d, T_WC[:3, 3], ray, visual_only, 1, m.body("mobilebase0_camera_mount").id, geom)
    return (None if dist < 0 else T_WC[:3, 3] + dist * ray), int(geom[0])


def assert_reprojected(err):
    """Reprojection errors (metres) of ray-cast points: exact to a micrometre for most; a
    point whose 4 x 4 pixels straddle a crease of a box (two faces of one geom, which the
    close camera sees over several pixels) gets a bilinear depth off by up to a few cm, so
    one in ten may miss by more than 5 mm."""
    assert np.median(err) < 1e-5, np.median(err)
    assert np.mean(err < 0.005) >= 0.9, np.sort(err)[-5:]
    assert err.max() < 0.05, err.max()


def flat_surface_points(env, T_WC, K, rng, n, max_depth=mv_panda.DEPTH_FAR - 0.1):
    """``n`` ray-cast points on flat geoms, each with the 4 x 4 pixels around it showing
    that geom (away from its edges) and nearer than ``max_depth`` metres."""
    m = env.sim.model._model
    mujoco.mj_kinematics(m, env.sim.data._data)
    ids = env.render_basecam_segmentation()
    flat = {m.geom(name).id for name in FLAT_GEOMS}
    found = []
    for _ in range(5000):
        uv = rng.uniform([2.0, 2.0], [62.0, 46.0])
        point, geom = ray_cast(env, T_WC, K, uv)
        c0, r0 = int(np.floor(uv[0] - 0.5)), int(np.floor(uv[1] - 0.5))
        block = ids[r0 - 1:r0 + 3, c0 - 1:c0 + 3]
        if point is None or geom not in flat or not np.all(block == geom):
            continue
        if cam.project_points(point[None], T_WC, K)[1][0] > max_depth:
            continue
        found.append(point)
        if len(found) == n:
            return np.array(found)
    raise AssertionError(f"found only {len(found)} flat surface points")


# --------------------------------------------------------------------------------------
# keypoints to pixels
# --------------------------------------------------------------------------------------
def test_receptive_field_is_where_each_feature_cell_looks():
    conv = E.MVPaperConv(input_channel=4)
    assert conv.receptive_field() == (5.5, 2)
    # all-positive weights and input keep every ReLU open: the input gradient of one
    # output cell is its receptive field, a box centred on the reported pixel
    with torch.no_grad():
        for layer in (conv.conv1, conv.conv2, conv.conv3):
            layer.weight.fill_(0.01)
            layer.bias.fill_(0.1)
    for row, col in ((0, 0), (7, 11), (18, 26)):
        x = torch.ones(1, 4, 48, 64, requires_grad=True)
        conv(x)[0, 0, row, col].backward()
        rows, cols = np.nonzero(x.grad[0, 0].numpy())
        offset, stride = conv.receptive_field()
        assert (rows.min() + rows.max() + 1) / 2 == offset + stride * row
        assert (cols.min() + cols.max() + 1) / 2 == offset + stride * col


def test_keypoints_to_pixels_maps_cell_centres_to_their_receptive_fields():
    # soft-argmax of a single bright cell (row 4, column 20) of a 19 x 27 map
    pool = E.MVSpatialSoftArgmax((1, 19, 27), learnable_temperature=False)
    maps = torch.zeros(1, 1, 19, 27)
    maps[0, 0, 4, 20] = 60.0
    kp = pool(maps)[0].numpy()
    np.testing.assert_allclose(geo.keypoints_to_pixels(kp, (19, 27), 5.5, 2), [[5.5 + 40, 5.5 + 8]], atol=1e-3)
    corners = geo.keypoints_to_pixels(np.array([[-1.0, -1.0], [1.0, 1.0]]), (19, 27), 5.5, 2)
    np.testing.assert_allclose(corners, [[5.5, 5.5], [57.5, 41.5]])


# --------------------------------------------------------------------------------------
# depth and reprojection
# --------------------------------------------------------------------------------------
def plane_depth(K, n_c, d, h=48, w=64):
    """Depth image (metres along the axis) of the plane n_c . p = d (camera frame)."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T  # z = 1
    return d / (rays @ n_c)


def test_depth_at_is_exact_on_a_slanted_plane_and_keeps_to_one_side_of_an_edge():
    K = cam.camera_intrinsics(64, 48, 60.0)
    n_c = np.array([0.6, -0.3, -0.74])
    n_c /= np.linalg.norm(n_c)
    depth = plane_depth(K, n_c, -1.0)
    uv = np.random.default_rng(0).uniform([2, 2], [62, 46], size=(50, 2))
    rays = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(K).T
    np.testing.assert_allclose(geo.depth_at(depth, uv), -1.0 / (rays @ n_c), rtol=1e-9)
    # a step: columns < 30 at 1.0 m, the rest at 1.5 m; between the two pixel centres the
    # depth is one side's, never a blend
    step = np.where(np.arange(64) < 30, 1.0, 1.5)[None, :].repeat(48, axis=0)
    got = geo.depth_at(step, np.array([[29.9, 20.0], [30.1, 20.0], [30.5, 20.0]]))
    np.testing.assert_allclose(got, [1.0, 1.5, 1.5])
    # a clipped (NaN) depth stays NaN
    assert np.isnan(geo.depth_at(np.full((48, 64), np.nan), [[10.0, 10.0]])[0])


@pytest.mark.parametrize("yaw", [-0.55, -0.2, 0.15])
def test_ray_cast_surface_points_reproject_through_the_normalised_depth(door_env, yaw):
    """Render a real scene at a fixed base yaw, cast camera rays at random (non-centre)
    pixels onto flat geoms, place a keypoint where each hit projects and reproject it with
    the observation's normalised depth image, its camera metadata and its base pose."""
    env = door_env
    env.base_yaw_range = (yaw, yaw)
    obs = env.reset(seed=3)
    meta = env.camera_metadata()
    T_WC = geo.camera_pose_world(meta, obs["base_pose"])
    np.testing.assert_allclose(T_WC, env.robots[0].camera_pose_world(), atol=1e-9)
    K = np.asarray(meta["intrinsics"])
    points = flat_surface_points(env, T_WC, K, np.random.default_rng(int(1000 * (yaw + 1))), 40)
    uv, _ = cam.project_points(points, T_WC, K)
    got = geo.reproject_keypoints(uv, obs["basecam_depth"], meta, obs["base_pose"])
    err = np.linalg.norm(got - points, axis=1)
    assert_reprojected(err)
    # points of a known surface: a grid on the cabinet's top face (+z of its top slab),
    # where visible and away from the slab's edges in the image
    g = env.sim.model._model.geom("cabinet_top_visual")
    R, centre = env.sim.data.geom_xmat[g.id].reshape(3, 3), env.sim.data.geom_xpos[g.id]
    xs, ys = np.meshgrid(np.linspace(-0.8, 0.8, 9) * g.size[0], np.linspace(-0.8, 0.8, 9) * g.size[1])
    face = centre + np.column_stack([xs.ravel(), ys.ravel(), g.size[2] * np.ones(xs.size)]) @ R.T
    uv, _ = cam.project_points(face, T_WC, K)
    ids = env.render_basecam_segmentation()
    c0, r0 = np.floor(uv[:, 0] - 0.5).astype(int), np.floor(uv[:, 1] - 0.5).astype(int)
    seen = np.array([1 <= c <= 61 and 1 <= r <= 45 and np.all(ids[r - 1:r + 3, c - 1:c + 3] == g.id)
                     for c, r in zip(c0, r0)])
    assert seen.sum() >= 5
    got = geo.reproject_keypoints(uv[seen], obs["basecam_depth"], meta, obs["base_pose"])
    assert np.linalg.norm(got - face[seen], axis=1).max() < 0.005


def test_reprojection_offline_from_the_dataset_records(door_dataset, door_env):
    """The same function, fed only what a dataset records (camera metadata, base pose,
    stored depth image), matches the ray-cast surface of the restored state."""
    env = door_env
    with h5py.File(door_dataset, "r") as f:
        camera, base_pose = geo.dataset_camera(f, "demo_2")
        depth = f["data/demo_2/obs/basecam_depth"][5]
        state = f["data/demo_2/states"][5]
    env.reset(seed=0)
    env.sim.set_state_from_flattened(state)
    env.sim.forward()
    T_WC = geo.camera_pose_world(camera, base_pose)
    # the base is held by damping and friction, not welded: it may creep by a micrometre
    np.testing.assert_allclose(T_WC, env.robots[0].camera_pose_world(), atol=1e-6)
    K = np.asarray(camera["intrinsics"])
    points = flat_surface_points(env, T_WC, K, np.random.default_rng(7), 20)
    uv, _ = cam.project_points(points, T_WC, K)
    err = np.linalg.norm(geo.reproject_keypoints(uv, depth, camera, base_pose) - points, axis=1)
    assert_reprojected(err)


# --------------------------------------------------------------------------------------
# segmentation labels
# --------------------------------------------------------------------------------------
def hover_over_target(env, height=0.10, away=0.06):
    """Put the grip site ``height`` above the grasp target and ``away`` metres beyond it
    horizontally as the base camera sees it (the camera looks down on the target from the
    side, so a hand right above it would hide it), hand pointing down, fingers closed, by
    setting the arm's joints; returns the grasp target's world position."""
    from mv_bench.tasks.scene import START_EEF_R_B

    robot, d = env.robots[0], env.sim.data._data
    target = d.xpos[env.sim.model.body_name2id(env.task_object_bodies[0])].copy()
    beyond = target[:2] - env.robots[0].camera_pose_world()[:2, 3]
    offset = np.r_[away * beyond / np.linalg.norm(beyond), height]
    T_WB = env.base_to_world()
    pos_B = T_WB[:3, :3].T @ (target + offset - T_WB[:3, 3])
    d.qpos[robot._ref_joint_pos_indexes] = env.arm_qpos_for_eef(pos_B, START_EEF_R_B,
                                                                q_start=d.qpos[robot._ref_joint_pos_indexes])
    d.qpos[robot._ref_gripper_joint_pos_indexes["right"]] = 0.0
    env.sim.forward()
    return target


@pytest.mark.parametrize("task,seed", [("door", 0), ("door", 4), ("lift", 0), ("lift", 7)])
def test_gripper_and_object_centres_are_labelled_so(task, seed, door_env, lift_env):
    """With the hand hovering above and beyond the grasp target (fingers closed), the pixel where the
    grip site (between the fingertips) projects is gripper, the handle bar's / block's
    centre is object; the label image is pixel for pixel the geom that a camera ray
    through each pixel centre hits first."""
    env = door_env if task == "door" else lift_env
    env.base_yaw_range = None
    env.reset(seed=seed)
    target = hover_over_target(env)
    d = env.sim.data._data
    labels, ids = env.basecam_labels(), env.render_basecam_segmentation()
    T_WC, K = env.robots[0].camera_pose_world(), env.camera_K
    grip = d.site_xpos[env.robots[0].eef_site_id["right"]]
    uv, z = cam.project_points(np.array([grip, target]), T_WC, K)
    assert np.all(z > 0) and np.all((uv >= 0) & (uv < [64, 48]))
    assert list(geo.label_at(labels, uv)) == [LABEL_GRIPPER, LABEL_OBJECT]
    # every pixel: the segmentation's geom is the ray cast's (a few may differ on edges)
    hits = np.array([[ray_cast(env, T_WC, K, (c + 0.5, r + 0.5))[1] for c in range(64)] for r in range(48)])
    assert np.mean(hits == ids) > 0.99
    lut = env.geom_labels()
    names = {env.sim.model.body_id2name(env.sim.model.geom_bodyid[g]) for g in np.unique(ids[labels == LABEL_GRIPPER])}
    assert names and all(n.startswith("gripper0_") or n == "robot0_link7" for n in names), names
    assert set(lut[np.unique(ids[labels == LABEL_ELSEWHERE])]) <= {LABEL_ELSEWHERE}
    assert (labels == LABEL_ELSEWHERE).sum() > 0.5 * labels.size


# --------------------------------------------------------------------------------------
# spread maths and selection
# --------------------------------------------------------------------------------------
def test_spread_and_two_sigma_volume_of_box_corners_in_a_moving_frame():
    half = np.array([0.03, 0.02, 0.01])
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    local = signs * half  # the 8 corners, centred on the frame's origin
    # each corner seen in a different world pose of the frame
    rng = np.random.default_rng(0)
    poses = []
    for _ in local:
        a = rng.uniform(-np.pi, np.pi)
        T = np.eye(4)
        T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
        T[:3, 3] = rng.uniform(-1, 1, 3)
        poses.append(T)
    poses = np.array(poses)
    world = np.einsum("nij,nj->ni", poses[:, :3, :3], local) + poses[:, :3, 3]
    back = geo.to_frame(world, poses)
    np.testing.assert_allclose(back, local, atol=1e-12)
    stats = geo.spread(back)
    # unbiased covariance of the corners: diag(half^2) * 8 / 7
    np.testing.assert_allclose(stats["cov"], np.diag(half ** 2) * 8 / 7, atol=1e-15)
    np.testing.assert_allclose(stats["mean"], 0.0, atol=1e-15)
    sigma = half * np.sqrt(8 / 7)
    expected = 4 / 3 * np.pi * np.prod(2 * sigma)
    assert stats["volume_2sigma"] == pytest.approx(expected, rel=1e-12)
    # by hand: 4/3 pi (0.06 m)(0.04 m)(0.02 m) (8/7)^1.5 = 4.18879 * 48 cm^3 * 1.22174 = 245.65 cm^3
    assert stats["volume_2sigma"] * 1e6 == pytest.approx(245.65, abs=0.01)
    assert geo.ellipsoid_volume(np.diag([1.0, 4.0, 9.0]), k=1) == pytest.approx(4 / 3 * np.pi * 6)
    # the same box, rotated: same eigenvalues, same volume
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    rotated = geo.spread(local @ R.T)
    np.testing.assert_allclose(rotated["eigenvalues"], np.sort(half ** 2 * 8 / 7), atol=1e-15)
    assert rotated["volume_2sigma"] == pytest.approx(expected, rel=1e-9)


def test_select_features_keeps_the_most_active_of_those_on_the_label_80_percent_of_the_time():
    S, F = 25, 6
    labels = np.full((S, F), LABEL_ELSEWHERE)
    hits = [25, 20, 19, 22, 24, 21]  # feature 2 misses the 20-of-25 bar
    for f, n in enumerate(hits):
        labels[:n, f] = LABEL_GRIPPER
    activations = np.tile([1.0, 5.0, 9.0, 3.0, 2.0, 4.0], (S, 1))
    chosen, hit, mean_act, n_qual = FT.select_features(labels, activations, LABEL_GRIPPER)
    assert list(chosen) == [1, 5, 3] and n_qual == 5
    np.testing.assert_allclose(hit, np.array(hits) / 25)
    np.testing.assert_allclose(mean_act, activations[0])
    chosen, _, _, n_qual = FT.select_features(labels, activations, LABEL_OBJECT)
    assert len(chosen) == 0 and n_qual == 0


def test_recording_window_rules():
    d = np.array([0.5, 0.4, 0.3, 0.2, 0.25, 0.3, 0.4, 0.5])
    assert FR.recording_window(4, d, 8, 3) == {"rule": "close", "anchor": 4, "start": 3, "stop": 6}
    assert FR.recording_window(0, d, 8, 3)["start"] == 0
    assert FR.recording_window(None, d, 8, 3) == {"rule": "closest_approach", "anchor": 3, "start": 2, "stop": 5}
    assert FR.recording_window(7, d, 8, 3)["start"] == 5  # moved earlier to fit
    assert FR.recording_window(None, d[:2], 2, 5) == {"rule": "closest_approach", "anchor": 1, "start": 0, "stop": 2}


def synthetic_samples(rng, checkpoint, episodes=2, steps=3):
    """PolicySamples of 2 members x 3 channels with known labels and 3D points: features 0
    and 1 always on the gripper, 2 on it 5 times in 6, 3 always on the object, 4 on it 4
    times in 6, 5 elsewhere; activation of feature f is f + 1. On-label points sit at a
    fixed offset in the gripper's / object's frame plus small noise."""
    from mv_bench.robots import mv_panda

    K = mv_panda.camera_intrinsics()
    T_BC = mv_panda.camera_pose_in_base()
    rec = FR.PolicySamples(checkpoint=checkpoint, n_members=2, n_channels=3)
    hit_pattern = {2: 5, 4: 4}
    noise = {}
    for e in range(episodes):
        base = np.array([0.0, 0.0, 0.0, rng.uniform(-0.5, 0.2)])
        T_WC = geo.camera_pose_world({"T_base_camera": T_BC}, base)
        rec.episodes.append({"seed": e, "base_pose": base.tolist(), "rule": "close", "anchor": 1, "start": 0,
                             "stop": steps, "image": np.zeros((48, 64, 3), np.uint8)})
        for t in range(steps):
            i = e * steps + t
            poses = []
            for centre in ((0.5, 0.0, 0.95), (0.6, 0.1, 0.8)):  # gripper, object
                T = np.eye(4)
                a = rng.uniform(-1, 1)
                T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
                T[:3, 3] = np.array(centre) + rng.normal(0, 0.02, 3)
                poses.append(T)
            labels, points = [], []
            for f in range(6):
                on_gripper = f in (0, 1) or (f == 2 and i < hit_pattern[2])
                on_object = f == 3 or (f == 4 and i < hit_pattern[4])
                T = poses[0] if on_gripper else poses[1]
                local = np.array([0.01 * f, 0.02, -0.01]) + rng.normal(0, 0.004, 3)
                noise.setdefault(f, []).append(local)
                points.append(T[:3, :3] @ local + T[:3, 3])
                labels.append(LABEL_GRIPPER if on_gripper else LABEL_OBJECT if on_object else LABEL_ELSEWHERE)
            points = np.array(points)
            rec.episode.append(e)
            rec.step.append(t)
            rec.pixels.append(cam.project_points(points, T_WC, K)[0])
            rec.points.append(points)
            rec.labels.append(np.array(labels))
            rec.activations.append(np.arange(1.0, 7.0))
            rec.activation_ranges.append(np.ones(6))
            rec.T_gripper.append(poses[0])
            rec.T_object.append(poses[1])
            rec.T_camera.append(T_WC)
    return rec, K, {f: np.array(v) for f, v in noise.items()}


def test_analysis_and_outputs_on_synthetic_samples(tmp_path):
    """Selection, spreads in the moving frames, and the three output files, on samples
    whose answer is known."""
    rng = np.random.default_rng(0)
    ckpt = tmp_path / "fake.pth"
    ckpt.write_bytes(b"weights")
    samples, results, local = {}, {}, {}
    for key in ("pi_m", "pi_f"):
        samples[key], K, local[key] = synthetic_samples(rng, str(ckpt))
        results[key] = FT.analyze(samples[key], "door_handle")
    res, local = results["pi_m"], local["pi_m"]
    assert [f["feature"] for f in res["selected"]] == ["m0c2", "m0c1", "m0c0", "m1c0"]
    assert [f["label"] for f in res["selected"]] == ["gripper"] * 3 + ["object"]
    assert res["qualifying"] == {"gripper": 3, "object": 1}
    f2 = res["selected"][0]
    assert f2["hit_fraction"] == pytest.approx(5 / 6) and f2["hits"] == 5 and f2["points_used"] == 5
    assert f2["mean_activation"] == pytest.approx(3.0)
    # the spread is that of the points in the gripper's frame, whatever the frame's motion
    f0 = res["selected"][2]
    np.testing.assert_allclose(f0["covariance_m2"], np.cov(local[0], rowvar=False), atol=1e-12)
    np.testing.assert_allclose(f0["mean_position_m"], local[0].mean(axis=0), atol=1e-12)
    assert f0["volume_2sigma_cm3"] == pytest.approx(geo.ellipsoid_volume(np.cov(local[0], rowvar=False)) * 1e6)
    provenance = {"task": "door", "env_name": "MVDoor", "episodes": 2, "steps": 3, "seeds": [0, 1], "horizon": 120}
    paths = FT.write_outputs(str(tmp_path / "out"), results, samples, K, provenance)
    assert sorted(os.listdir(tmp_path / "out")) == ["features.png", "keypoints.npz", "summary.json", "summary.md"]
    assert os.path.getsize(paths[0]) > 10_000
    with open(paths[1]) as f:
        summary = json.load(f)
    pol = summary["policies"]["pi_m"]
    assert pol["selected"][0]["feature"] == "m0c2" and "_draw" not in pol
    with open(paths[2]) as f:
        md = f.read()
    assert "| pi_m | m0c2 | gripper | 3 | 0.83 (5/6) |" in md and "fewer than 3" in md
    back = FF.load_keypoints(paths[3])  # the frames and every feature's keypoints, as recorded
    assert back["label_names"] == ("elsewhere", "gripper", "object") and set(back) == {"label_names", "pi_m", "pi_f"}
    kp, a = back["pi_m"], samples["pi_m"].arrays()
    assert kp["images"].shape == (2, 48, 64, 3) and int(kp["channels"]) == 3
    np.testing.assert_array_equal(kp["episode"], a["episode"])
    np.testing.assert_allclose(kp["pixels"], a["pixels"], rtol=1e-6)
    np.testing.assert_array_equal(kp["labels"], a["labels"])
    assert kp["flat"].shape == a["labels"].shape and not kp["flat"].any()  # every range is 1


def test_a_dead_channel_at_the_image_centre_is_not_selected():
    """A channel whose map is flat (zero after the ReLU, or any constant) has its keypoint
    at the image centre, which the base camera's arc keeps on the workspace centre: here
    it is on the object in every sample, with the highest mean activation (a constant map
    of 7). Without the flat mask it is the first one selected; with it, it is left out."""
    S, F = 25, 4
    labels = np.full((S, F), LABEL_ELSEWHERE)
    labels[:, 0] = LABEL_OBJECT  # the dead channel: on the object in all 25 samples
    labels[:21, 1] = LABEL_OBJECT  # a live one, 21 of 25
    labels[:24, 2] = LABEL_OBJECT  # a live one, 24 of 25
    activations = np.tile([7.0, 3.0, 2.0, 5.0], (S, 1))
    ranges = np.tile([0.0, 1.5, 0.9, 2.0], (S, 1))
    flat = FT.flat_samples(ranges)
    assert flat[:, 0].all() and not flat[:, 1:].any()
    chosen, _, _, n_qual = FT.select_features(labels, activations, LABEL_OBJECT)  # the old rule
    assert list(chosen) == [0, 1, 2] and n_qual == 3
    chosen, hit, _, n_qual = FT.select_features(labels, activations, LABEL_OBJECT, flat=flat)
    assert list(chosen) == [1, 2] and n_qual == 2 and hit[0] == 0.0
    # flat in some samples only: those are misses, so 6 flat samples of 25 keep it below 20 of 25
    partly = np.zeros((S, F), bool)
    partly[:6, 1] = True
    _, hit, _, n_qual = FT.select_features(labels, activations, LABEL_OBJECT, flat=partly)
    assert hit[1] == pytest.approx(15 / 25) and n_qual == 2  # channels 0 (not flat here) and 2, not 1
    assert FT.select_features(labels, activations, LABEL_OBJECT, flat=partly)[0].tolist() == [0, 2]
    # a map whose range is within DEAD_EPS of flat is flat; one just above is not
    assert FT.flat_samples([[FT.DEAD_EPS, 2 * FT.DEAD_EPS]]).tolist() == [[True, False]]


def test_analysis_leaves_out_a_dead_feature_and_counts_it(tmp_path):
    """In the synthetic samples, feature 5 (m1c2, elsewhere) is made dead and moved onto
    the object in every sample at one fixed point (the workspace centre): it would be the
    most active, perfectly consistent object feature; the analysis leaves it out of the
    selection and the most-consistent lists, and the summary counts it."""
    rng = np.random.default_rng(1)
    ckpt = tmp_path / "fake.pth"
    ckpt.write_bytes(b"weights")
    rec, K, _ = synthetic_samples(rng, str(ckpt))
    for i in range(len(rec.labels)):
        rec.labels[i][5] = LABEL_OBJECT
        rec.points[i][5] = [0.6, 0.1, 0.8]
        rec.activation_ranges[i][5] = 0.0
    res = FT.analyze(rec, "door_handle")
    assert res["dead"] == {"count": 1, "features": ["m1c2"]} and res["flat_samples"] == len(rec.labels)
    assert "m1c2" not in [f["feature"] for f in res["selected"]]
    assert [f["feature"] for f in res["selected"]] == ["m0c2", "m0c1", "m0c0", "m1c0"]
    assert all(c["feature"] != "m1c2" for lst in res["most_consistent"].values() for c in lst)
    assert res["most_consistent"]["object"][0]["feature"] == "m1c0"
    # the same samples with the feature live: it is selected first on the object (what the fix prevents)
    for r in rec.activation_ranges:
        r[5] = 1.0
    live = FT.analyze(rec, "door_handle")
    assert [f["feature"] for f in live["selected"] if f["label"] == "object"][0] == "m1c2"
    assert live["dead"]["count"] == 0
    # the count reaches summary.md
    summary = {"task": "door", "episodes": 2, "steps": 3, "seeds": [0, 1], "date": "today",
               "policies": {"pi_m": res, "pi_f": live}}
    md = FT.summary_markdown(summary)
    assert "left out of the selection): 1 (m1c2)" in md and "left out of the selection): 0;" in md


# --------------------------------------------------------------------------------------
# per-member keypoints
# --------------------------------------------------------------------------------------
def test_reader_matches_the_policy_members_and_recording_refuses_only_vmap(checkpoints, door_env):
    from mv_bench.training.policy import CheckpointPolicy

    pi_m, pi_f = (CheckpointPolicy(p) for p in checkpoints)
    env = door_env
    env.base_yaw_range = None
    obs = env.reset(seed=11)
    for policy, members in ((pi_m, 2), (pi_f, 1)):
        reader = FR.SoftArgmaxReader(policy)
        policy.reset()
        action = policy(obs)
        feats = reader(obs)
        assert feats["keypoints"].shape == (members, 32, 2) and feats["activations"].shape == (members, 32)
        np.testing.assert_allclose(feats["actions"].mean(axis=0), action, atol=1e-5)
        if members > 1:
            np.testing.assert_allclose(feats["actions"], policy.rollout_policy.last_member_actions, atol=1e-5)
        assert np.all(np.abs(feats["keypoints"]) <= 1) and np.all(feats["activations"] >= 0)
        px = feats["pixels"]
        assert np.all((px >= 5.5) & (px <= [57.5, 41.5]))
    # a channel zeroed after the ReLU: a flat map (range 0, peak 0), its keypoint the centre
    conv = next(m for m in FR.SoftArgmaxReader(pi_f).net.modules() if isinstance(m, E.MVPaperConv)).conv3
    with torch.no_grad():
        conv.weight[5] = 0.0
        conv.bias[5] = -1.0
    feats = FR.SoftArgmaxReader(pi_f)(obs)
    assert feats["ranges"][0, 5] == 0.0 and feats["activations"][0, 5] == 0.0
    np.testing.assert_allclose(feats["keypoints"][0, 5], [0.0, 0.0], atol=1e-6)
    assert not FT.flat_samples(feats["ranges"]).all()
    actor = pi_m.rollout_policy.policy.nets["policy"]
    batch = pi_m.rollout_policy._prepare_observation(pi_m.prepare(obs))
    actor.batching = "vmap"
    with pytest.raises(RuntimeError, match="vmap"), E.record_soft_argmax(actor.template), torch.no_grad():
        actor(batch)
    actor.batching = "loop"  # the members one by one: every pool call is recorded
    feats = FR.SoftArgmaxReader(pi_m)(obs)
    with E.record_soft_argmax(actor.template) as records, torch.no_grad():
        actor(batch)
    assert len(records) == 2
    np.testing.assert_allclose(np.stack([r.keypoints[0].numpy() for r in records]), feats["keypoints"], atol=1e-5)


# --------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------
def run_cli(*argv):
    return FT.main(list(argv))


def check_outputs(out, episodes, steps, members=(2, 1)):
    assert sorted(os.listdir(out)) == ["features.png", "keypoints.npz", "summary.json", "summary.md"]
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    keypoints = FF.load_keypoints(os.path.join(out, FF.FILENAME))
    for key, n in zip(("pi_m", "pi_f"), members):
        kp = keypoints[key]
        assert len(kp["images"]) == episodes and kp["pixels"].shape == (episodes * steps, 32 * n, 2)
        assert kp["labels"].shape == kp["flat"].shape == (episodes * steps, 32 * n) and int(kp["channels"]) == 32
    assert summary["task"] == "door" and summary["episodes"] == episodes and summary["steps"] == steps
    assert summary["seeds"] == list(range(summary["seeds"][0], summary["seeds"][0] + episodes))
    for key, n in zip(("pi_m", "pi_f"), members):
        pol = summary["policies"][key]
        assert pol["members"] == n and pol["features"] == 32 * n and len(pol["sha256"]) == 64
        assert pol["samples"] == episodes * steps and len(pol["episodes"]) == episodes
        for ep in pol["episodes"]:
            assert ep["rule"] in ("close", "closest_approach") and ep["stop"] - ep["start"] == steps
        assert set(pol["qualifying"]) == {"gripper", "object"}
        assert pol["dead"]["count"] == len(pol["dead"]["features"])
        assert 0 <= pol["flat_samples"] <= pol["features"] * pol["samples"]
        assert len(pol["selected"]) <= 6
        for feat in pol["selected"]:
            assert feat["hit_fraction"] >= 0.8 and feat["label"] in ("gripper", "object")
            if feat["volume_2sigma_cm3"] is not None:
                assert feat["volume_2sigma_cm3"] >= 0
    # both policies saw the same views
    assert ([e["base_pose"] for e in summary["policies"]["pi_m"]["episodes"]]
            == [e["base_pose"] for e in summary["policies"]["pi_f"]["episodes"]])
    with open(os.path.join(out, "summary.md")) as f:
        md = f.read()
    assert "| policy | feature | label | mean activation | hit fraction | 2σ volume (cm^3) |" in md
    assert md.count("left out of the selection): ") == 2
    return summary


def test_analyze_features_end_to_end_fast(checkpoints, tmp_path):
    out = str(tmp_path / "door")
    assert run_cli("--policy-m", checkpoints[0], "--policy-f", checkpoints[1], "--task", "door",
                   "--episodes", "1", "--steps", "2", "--horizon", "8", "--out", out) == 0
    check_outputs(out, 1, 2)


@pytest.mark.slow
def test_analyze_features_end_to_end_paper_sized(checkpoints, tmp_path):
    out = str(tmp_path / "door")
    assert run_cli("--policy-m", checkpoints[0], "--policy-f", checkpoints[1], "--task", "door",
                   "--episodes", "5", "--steps", "5", "--out", out) == 0
    check_outputs(out, 5, 5)


def test_bad_input_is_one_line_and_exit_2(checkpoints, tmp_path, capsys):
    cases = [
        (["--policy-m", str(tmp_path / "nope.pth"), "--policy-f", checkpoints[1], "--task", "door"], "does not exist"),
        (["--policy-m", checkpoints[0], "--policy-f", checkpoints[1], "--task", "fly"], "unknown task"),
        (["--policy-m", checkpoints[0], "--policy-f", checkpoints[1], "--task", "lift"], "not MVLift"),
        (["--policy-m", checkpoints[0], "--policy-f", checkpoints[1], "--task", "door", "--steps", "0"], "--steps"),
    ]
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    cases.append((["--policy-m", str(junk), "--policy-f", checkpoints[1], "--task", "door"], "cannot load"))
    for argv, text in cases:
        assert run_cli(*argv, "--out", str(tmp_path / "out")) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and text in err and err.startswith(FT.PROG), err
    assert not (tmp_path / "out").exists()
