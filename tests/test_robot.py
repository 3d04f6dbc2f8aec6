"""The MVPanda robot: the base on the arc, the camera that moves with it, a base that holds
still under contact, and views restored exactly from a saved state."""
import numpy as np
import pytest
import robosuite

import mv_bench  # noqa: F401
from mv_bench.robots import camera as cam
from mv_bench.robots import mv_panda
from mv_bench.robots.placement import optical_axis_miss
from mv_bench.tasks.base import MVEnv
from mv_bench.tasks.scene import add_table


class RobotTestScene(MVEnv):
    """A table in front of the nominal base and nothing else."""

    default_horizon = 200

    def _load_scene(self, arena):
        add_table(arena, "table", (0.80, 0.0), 0.80, (0.30, 0.45))
        return []

    def _check_success(self):
        return False

    def reward(self, action=None):
        return 0.0


def make(view="multiview", **kw):
    return robosuite.make("RobotTestScene", robots="MVPanda", view=view, **kw)


@pytest.fixture(scope="module")
def env():
    e = make(seed=3)
    yield e
    e.close()


def test_robosuite_make_builds_mvpanda_with_base_joints_and_camera(env):
    robot = env.robots[0]
    assert isinstance(robot, mv_panda.MVPandaRobot)
    assert env.action_dim == 7  # 6-DOF EE velocity + gripper: no base actions
    joints = [env.sim.model.joint_id2name(i) for i in range(env.sim.model.njnt)]
    assert [j for j in joints if "mobile" in j] == ["mobilebase0_joint_mobile_x", "mobilebase0_joint_mobile_y",
                                                     "mobilebase0_joint_mobile_yaw"]
    # the camera is a descendant of the base body, so it moves with the base
    cam_body = env.sim.model.cam_bodyid[env.sim.model.camera_name2id(robot.camera_name)]
    chain = [cam_body]
    while chain[-1] != 0:
        chain.append(env.sim.model.body_parentid[chain[-1]])
    assert robot.base_body_id in chain


def test_visual_meshes_are_low_poly(env):
    """Rendering cost grows with vertices: the whole scene's visual meshes stay small
    (robosuite's stock Panda visuals alone have ~345k vertices)."""
    model = env.sim.model._model
    assert model.nmeshvert < 30_000


def test_reset_places_base_on_arc_and_camera_sees_centre():
    e = make(view="multiview", seed=11)
    for yaw in (-0.59, -0.2, 0.0, 0.19):
        e.base_yaw_range = (yaw, yaw)
        e.view = "fixed"  # noise off
        obs = e.reset()
        pose = e.robots[0].get_base_pose()
        assert pose.yaw == pytest.approx(yaw, abs=1e-9)
        np.testing.assert_allclose(obs["base_pose"], pose.as_array())
        # the simulated camera's optical axis passes through the workspace centre
        T_WC = e.robots[0].camera_pose_world()
        miss, along = optical_axis_miss(pose.as_matrix(), e.T_BC, e.workspace_centre, e.camera_distance)
        assert miss < 1e-9 and abs(along) < 1e-9
        np.testing.assert_allclose(T_WC, pose.as_matrix() @ e.T_BC, atol=1e-6)
        # ... and the centre projects to the image centre (64x48: (32, 24))
        uv, z = cam.project_points(e.workspace_centre[None], T_WC, e.camera_K)
        np.testing.assert_allclose(uv[0], [32.0, 24.0], atol=0.5)
        assert z[0] == pytest.approx(e.camera_distance, abs=1e-6)
    e.close()


def test_camera_image_changes_with_base_yaw():
    e = make(view="fixed", base_yaw_range=(-0.59, -0.59), seed=0)
    left = e.reset()["basecam_image"].astype(int)
    e.base_yaw_range = (0.19, 0.19)
    right = e.reset()["basecam_image"].astype(int)
    e.close()
    assert np.abs(left - right).mean() > 5.0


def test_projection_matches_rendered_depth(env):
    """The depth image, denormalised, agrees with the geometry: the pixel at the image
    centre sees the workspace-centre plane region at the known camera distance, and
    reprojecting every pixel lands on the scene (the table top at 0.80 m where it is seen)."""
    obs = env.reset()
    depth = mv_panda.DEPTH_NEAR + obs["basecam_depth"][..., 0] * (mv_panda.DEPTH_FAR - mv_panda.DEPTH_NEAR)
    T_WC = env.robots[0].camera_pose_world()
    v, u = np.mgrid[0:48, 0:64]
    pts = cam.reproject_pixels(np.stack([u.ravel() + 0.5, v.ravel() + 0.5], 1), depth.ravel(), T_WC, env.camera_K)
    # world points seen are above the floor (z >= 0) and below the camera
    assert pts[:, 2].min() > -0.01
    assert pts[:, 2].max() < T_WC[2, 3]
    # some pixels see the table top, and there the height is 0.80 m to the millimetre
    on_table = (np.abs(pts[:, 0] - 0.80) < 0.3) & (np.abs(pts[:, 1]) < 0.4) & (np.abs(pts[:, 2] - 0.80) < 0.01)
    assert on_table.sum() > 20
    assert np.abs(pts[on_table, 2] - 0.80).mean() < 0.002


def test_base_holds_still_under_contact_forces():
    """Press the gripper down onto the table for a whole episode: the base may drift by
    less than 1 mm and 0.1 degree."""
    e = make(view="multiview", seed=5)
    e.reset()
    before = e.robots[0].get_base_pose()
    touching = 0
    for _ in range(120):  # 12 s
        obs, *_ = e.step(np.array([0.3, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]))
        names = [(e.sim.model.geom_id2name(c.geom1), e.sim.model.geom_id2name(c.geom2))
                 for c in e.sim.data.contact[: e.sim.data.ncon]]
        touching += any("table_top" in pair and any(n.startswith("gripper0") for n in pair) for pair in names)
    after = e.robots[0].get_base_pose()
    e.close()
    assert touching > 50, "the gripper should be pressing on the table for most of the episode"
    assert np.hypot(after.x - before.x, after.y - before.y) < 1e-3
    assert abs(np.degrees(after.yaw - before.yaw)) < 0.1


def test_restored_state_gives_identical_image():
    e = make(view="multiview", seed=21)
    e.reset()
    for _ in range(5):
        e.step(np.array([0.5, -0.2, 0.1, 0.0, 0.0, 0.2, -1.0]))
    state = e.sim.get_state().flatten()
    image = e.render_basecam()[0].copy()
    e.reset()  # another base pose
    assert not np.array_equal(e.render_basecam()[0], image)
    e.sim.set_state_from_flattened(state)
    e.sim.forward()
    assert np.array_equal(e.render_basecam()[0], image)
    e.close()


def test_camera_intrinsics_and_pose_are_exposed():
    K = mv_panda.camera_intrinsics()
    assert K[0, 2] == 32 and K[1, 2] == 24
    assert mv_panda.CAMERA_FOVY_DEG == 70.0  # the paper's
    assert K[1, 1] == pytest.approx(24 / np.tan(np.radians(35.0)))  # 34.28 px
    T_BC = mv_panda.camera_pose_in_base()
    d = mv_panda.CAMERA_DISTANCE
    assert 0.25 <= d <= 0.45
    # the optical axis meets the aim point d in front of the camera ...
    np.testing.assert_allclose(T_BC[:3, 3] + d * T_BC[:3, 2], mv_panda.CAMERA_AIM_B, atol=1e-12)
    # ... tilted 48 deg from straight down, heading 88 deg from +x towards -y (worked by hand:
    # the camera stands d cos 48 = 0.2342 m above the aim point and d sin 48 = 0.2601 m from
    # it horizontally, to the left of the workspace: x = 0.55 - 0.2601 cos 88 = 0.5409,
    # y = 0.2601 sin 88 = 0.2599)
    np.testing.assert_allclose(T_BC[:3, 3], [0.5409, 0.2599, 1.0542], atol=1e-4)
    # no roll: the image's rows are level
    assert abs(T_BC[2, 0]) < 1e-12


def test_renders_in_a_process_shown_no_gpu():
    """Ray gives a task that asks for no GPU CUDA_VISIBLE_DEVICES="", from which robosuite
    alone cannot pick an EGL device; importing mv_bench makes it render anyway."""
    import os
    import subprocess
    import sys

    code = ("import mv_bench, robosuite, numpy as np\n"
            "env = robosuite.make('MVLift', robots='MVPanda', view='fixed', seed=0)\n"
            "obs = env.reset()\n"
            "print(obs['basecam_image'].shape, int(np.ptp(obs['basecam_image'])) > 0)\n")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_EGL_DEVICE_ID"}
    env.update(CUDA_VISIBLE_DEVICES="", MUJOCO_GL="egl")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "(48, 64, 3) True"
