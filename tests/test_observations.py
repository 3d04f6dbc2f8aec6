"""The observation path's shortcuts give robosuite's observations exactly: MVPandaRobot's
proprioceptive sensors return what robosuite's own sensors return (value, dtype, shape),
and MVEnv's one-pass ``_get_observations`` builds the same dict, cache and observable
state as robosuite's ``_get_observations(force_update=True)``, corrupters, filters and
delayers included; and the base camera's render makes robosuite's ``MjSim.render`` calls
and gives its bytes, and leaves robosuite's mjgui markers out with no pixel changed."""
from __future__ import annotations

import numpy as np
import pytest
from robosuite.environments.base import MujocoEnv
from robosuite.robots.fixed_base_robot import FixedBaseRobot

from mv_bench.tasks import TASKS, make_env
from mv_bench.tasks.base import MVArena

OBSERVABLE_STATE = ("_time_since_last_sample", "_sampled", "_current_delay")


def _same_value(a, b, where):
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
    assert a.tobytes() == b.tobytes(), f"{where}: values differ"


# two tasks for time (the robot's sensors are the same in every task): a cabinet and a block task
@pytest.mark.parametrize("task", ["door", "stack"])
def test_robot_sensors_return_robosuites_values(task):
    env = make_env(task, view="multiview", seed=0, has_offscreen_renderer=False, use_camera_obs=False)
    env.reset(seed=1)
    robot = env.robots[0]
    stock = FixedBaseRobot.setup_observables(robot)  # robosuite's sensors, same names
    ours = env._observables
    replaced = [name for name in stock if ours[name]._sensor.__qualname__.startswith("MVPandaRobot.")]
    assert len(replaced) == 8, replaced
    rng = np.random.default_rng(0)
    low, high = env.action_spec
    for t in range(15):
        env.step(rng.uniform(low, high))
        for name in stock:
            cache = {}
            _same_value(ours[name]._sensor(cache), stock[name]._sensor(cache), f"step {t}: {name}")
    env.close()


def _deterministic_noise(observable):
    """A corrupter, filter and delayer that change values and clocks, the same in every env."""
    observable.set_corrupter(lambda x: np.asarray(x) * 2.0 + 1.0)
    observable.set_filter(lambda x: np.asarray(x) - 0.5)
    observable.set_delayer(lambda: 0.01)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_one_pass_observations_equal_robosuites(task):
    kw = dict(view="multiview", seed=4)
    ours, stock = make_env(task, **kw), make_env(task, **kw)
    # the reference: robosuite's own gathering, every observable forced each step
    stock._get_observations = lambda force_update=False: MujocoEnv._get_observations(stock, force_update=True)
    for env in (ours, stock):
        names = list(env._observables)
        _deterministic_noise(env._observables[names[1]])  # a proprio observable
        env._observables[names[-1]].set_active(False)  # an inactive one is updated, not returned
        env._observables[names[2]].set_enabled(False)  # a disabled one is neither
    obs_a, obs_b = ours.reset(seed=2), stock.reset(seed=2)
    rng = np.random.default_rng(1)
    low, high = ours.action_spec
    for t in range(12):
        assert list(obs_a) == list(obs_b), f"step {t}: keys"
        for k in obs_a:
            _same_value(obs_a[k], obs_b[k], f"step {t}: {k}")
        assert list(ours._obs_cache) == list(stock._obs_cache)
        for k in ours._obs_cache:
            _same_value(ours._obs_cache[k], stock._obs_cache[k], f"step {t}: cache {k}")
        for name, o in ours._observables.items():
            for attr in OBSERVABLE_STATE:
                assert getattr(o, attr) == getattr(stock._observables[name], attr), f"step {t}: {name}.{attr}"
            _same_value(o._current_observed_value, stock._observables[name]._current_observed_value, f"{name} value")
        action = rng.uniform(low, high)
        (obs_a, *_), (obs_b, *_) = ours.step(action), stock.step(action)
    ours.close()
    stock.close()


MJGUI_MARKERS = {f"{side}_eef_target_{shape}" for side in ("left", "right") for shape in ("box", "sphere")}


@pytest.mark.parametrize("task", sorted(TASKS))
def test_base_camera_images_are_those_with_robosuites_mjgui_markers_drawn(task):
    """The offscreen render leaves out geom group ``MJGUI_MARKER_GROUP``, which holds
    robosuite's mjgui markers and nothing else; drawing them changes no byte of the RGB
    image, the depth or the segmentation, over random steps and base poses."""
    env = make_env(task, view="multiview", seed=2)
    m, group = env.sim.model, MVArena.MJGUI_MARKER_GROUP
    assert {m.geom_id2name(g) for g in range(m.ngeom) if m.geom_group[g] == group} == MJGUI_MARKERS
    rng = np.random.default_rng(0)
    low, high = env.action_spec
    env.reset()
    vopt = env.sim._render_context_offscreen.vopt
    for t in range(24):
        assert vopt.geomgroup[group] == 0, "the markers are drawn"
        images = []
        for shown in (0, 1):
            vopt.geomgroup[group] = shown
            rgb, depth, normalised = env._render_basecam_images(64, 48)
            images.append((rgb, depth, normalised, env.render_basecam_segmentation()))
        vopt.geomgroup[group] = 0
        for name, hidden, drawn in zip(("rgb", "depth", "normalised depth", "segmentation"), *images):
            assert hidden.tobytes() == drawn.tobytes(), f"step {t}: {name} differs"
        done = env.step(rng.uniform(low, high))[2]
        if done or t % 8 == 7:
            env.reset()
    env.close()


# two tasks for time (the render path is the same in every task): two scenes of different extent
@pytest.mark.parametrize("task", ["door", "pick_and_insert"])
def test_base_camera_render_is_robosuites(task):
    """``_render_basecam_raw`` makes MuJoCo's calls itself for an RGB-D image in the
    offscreen buffer: the bytes of robosuite's ``MjSim.render`` of the same camera, over
    random steps and resets; a larger image goes through robosuite's path."""
    env = make_env(task, view="multiview", seed=3)
    env.reset()
    rng = np.random.default_rng(1)
    low, high = env.action_spec
    name = env.robots[0].camera_name
    for t in range(20):
        for width, height in ((64, 48), (32, 24), (128, 96)):
            ours = env._render_basecam_raw(width, height)
            stock = env.sim.render(camera_name=name, width=width, height=height, depth=True)
            for a, b in zip(ours, stock):
                assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), (t, width)
        if env.step(rng.uniform(low, high))[2] or t % 7 == 6:
            env.reset()
    env.close()
