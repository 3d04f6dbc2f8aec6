"""The discrete training-view sets of held-out-view studies: ``MVEnv(base_yaws=...)`` and
``placement.sample_base_pose_from_yaws``."""
import numpy as np
import pytest

import mv_bench  # noqa: F401
from mv_bench.data.dataset import env_meta
from mv_bench.robots import mv_panda
from mv_bench.robots.placement import (SEED_POS_NOISE, SEED_YAW_NOISE, check_yaw_set, sample_base_pose,
                                       sample_base_pose_from_yaws)
from mv_bench.tasks import make_env

SPARSE3 = (-0.59, -0.20, 0.20)
T_BC = mv_panda.camera_pose_in_base()
CENTRE = np.array([0.55, 0.0, mv_panda.CAMERA_AIM_B[2]])


def test_the_sampler_draws_a_member_then_the_usual_noise_in_a_fixed_order():
    rng = np.random.default_rng(3)
    poses = [sample_base_pose_from_yaws(T_BC, CENTRE, 1.0, rng, SPARSE3) for _ in range(200)]
    nearest = [min(SPARSE3, key=lambda y: abs(p.yaw - y)) for p in poses]
    assert all(abs(p.yaw - y) <= SEED_YAW_NOISE + 1e-12 for p, y in zip(poses, nearest))
    assert set(nearest) == set(SPARSE3)  # every member is drawn
    # draw order: one integer (the member), then exactly sample_base_pose's draws at that yaw
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    got = sample_base_pose_from_yaws(T_BC, CENTRE, 1.0, a, SPARSE3, nominal_yaw=0.3)
    k = int(b.integers(len(SPARSE3)))
    want = sample_base_pose(T_BC, CENTRE, 1.0, b, nominal_yaw=0.3, fixed_yaw=SPARSE3[k],
                            pos_noise=SEED_POS_NOISE, yaw_noise=SEED_YAW_NOISE)
    assert got == want and a.random() == b.random()  # and the generators are left in step


@pytest.mark.parametrize("bad", [(), [], "0.2", [0.1, float("nan")], [0.1, "x"], None, 0.2])
def test_a_bad_yaw_set_is_a_value_error(bad):
    with pytest.raises(ValueError, match="base yaws"):
        check_yaw_set(bad)


def test_base_yaws_and_base_yaw_range_exclude_each_other():
    with pytest.raises(ValueError, match="exclude each other"):
        make_env("door", view="multiview", base_yaws=SPARSE3, base_yaw_range=(-0.1, 0.1),
                 has_offscreen_renderer=False)


def test_the_env_draws_every_member_within_noise_and_a_seed_reproduces_the_pose():
    env = make_env("door", view="multiview", base_yaws=SPARSE3, seed=0, has_offscreen_renderer=False)
    try:
        nominal = type(env).nominal_base_yaw
        drawn = []
        for seed in range(24):
            pose = env.reset(seed=seed)["base_pose"]
            offset = pose[3] - nominal
            member = min(SPARSE3, key=lambda y: abs(offset - y))
            assert abs(offset - member) <= SEED_YAW_NOISE + 1e-9
            on_arc = env.base_pose_for_yaw(member)
            assert np.all(np.abs(pose[:2] - [on_arc.x, on_arc.y]) <= np.array(mv_panda.BASE_POS_NOISE[:2]) + 1e-9)
            drawn.append(member)
        assert set(drawn) == set(SPARSE3)
        again = env.reset(seed=5)["base_pose"]
        env.reset(seed=6)
        np.testing.assert_array_equal(env.reset(seed=5)["base_pose"], again)
        assert env_meta(env)["env_kwargs"]["base_yaws"] == list(SPARSE3)
    finally:
        env.close()


def test_spaces_are_those_of_the_other_variants():
    specs = []
    for kwargs in ({"view": "multiview"}, {"view": "fixed"}, {"view": "multiview", "base_yaws": SPARSE3}):
        env = make_env("door", seed=0, **kwargs)
        obs = env.reset()
        specs.append(({k: (np.asarray(v).shape, np.asarray(v).dtype) for k, v in obs.items()},
                      [a.tolist() for a in env.action_spec]))
        env.close()
    assert specs[0] == specs[1] == specs[2]
