"""Demonstrations from a person, with robosuite's devices (keyboard, SpaceMouse).

``record_teleop`` runs the recording loop with any object that implements robosuite's
``Device`` interface (``start_control()``, ``get_controller_state()`` returning ``dpos``,
``raw_drotation``, ``grasp``, ``reset``), so headless tests drive it with a
``ScriptedDevice`` that replays a fixed sequence of device states. Successful episodes are
appended to the dataset (same format as ``mv-bench collect``); an episode the operator
resets, or one that reaches the horizon without success, is discarded.

The device's translation (metres-ish per step, as robosuite scales it) and rotation map to
the task's normalised base-frame velocity actions: the operator moves the gripper as seen
from behind the robot, whatever the base pose.
"""
from __future__ import annotations

import os

import numpy as np

# robosuite.devices imports its keyboard device, whose pynput backend needs a display;
# headless (tests, CI) use pynput's dummy backend, so the Device interface imports.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("PYNPUT_BACKEND", "dummy")

from robosuite.devices.device import Device  # noqa: E402

from mv_bench.data.dataset import DatasetWriter, env_meta


def device_action(env, state: dict, pos_gain: float = 1.0, rot_gain: float = 1.0) -> np.ndarray:
    """The env action (normalised, base frame) for one device state.

    ``state["dpos"]`` is the device's translation this step and ``raw_drotation`` its
    roll-pitch-yaw change, both in the robot's frame; they are scaled by the gains, in
    units of the controller's per-step limits, and clipped to [-1, 1]."""
    controller = env.robots[0].part_controllers["right"]
    out_max = np.asarray(controller.output_max, dtype=float)
    dpos = np.asarray(state["dpos"], dtype=float) * pos_gain / out_max[0]
    arm = dpos
    if env.action_dim == 7:
        drot = np.asarray(state["raw_drotation"], dtype=float) * rot_gain / out_max[3]
        arm = np.concatenate([dpos, drot])
    grasp = 1.0 if state["grasp"] else -1.0
    return np.concatenate([np.clip(arm, -1.0, 1.0), [grasp]])


class ScriptedDevice(Device):
    """A robosuite ``Device`` that replays a list of controller states (dicts with
    ``dpos``, ``raw_drotation``, ``grasp``, ``reset``), then reports no motion."""

    def __init__(self, env, states):
        super().__init__(env)
        self.states = list(states)
        self._reset_internal_state()
        self._i = 0

    def start_control(self):
        self._reset_internal_state()

    def get_controller_state(self):
        if self._i < len(self.states):
            state = self.states[self._i]
            self._i += 1
            return state
        return dict(dpos=np.zeros(3), rotation=np.eye(3), raw_drotation=np.zeros(3), grasp=False, reset=False)

    def _postprocess_device_outputs(self, dpos, drotation):
        return dpos, drotation


def record_teleop(env, device, out: str, episodes: int, seed: int = 0, pos_gain=1.0, rot_gain=1.0,
                  on_step=None) -> dict:
    """Record up to ``episodes`` episodes from ``device`` and append the successful ones to
    ``out``. Episode i resets the env with seed ``seed * 1_000_003 + i``. ``on_step(env)``
    is called after every step (a viewer's render, for instance). Returns counts."""
    writer = DatasetWriter(out, env_meta(env), resume=True, append=True)
    # number attempts after every demo this file and its pending parts already hold, so
    # that sessions do not repeat initial conditions
    done_before = writer.done_attempts()
    start = max(writer.existing_demos, done_before[-1] + 1 if done_before else 0)
    kept = discarded = 0
    for attempt in range(start, start + episodes):
        env_seed = seed * 1_000_003 + attempt
        obs = env.reset(seed=env_seed)
        device.start_control()
        episode = dict(obs=[], next_obs=[], actions=[], rewards=[], dones=[], states=[],
                       model_file=env.model.get_xml(), base_pose=np.asarray(obs["base_pose"]).copy(), seed=env_seed)
        success = done = False
        while not done:
            state = device.get_controller_state()
            if state["reset"]:
                break
            action = device_action(env, state, pos_gain, rot_gain)
            sim_state = env.sim.get_state().flatten()
            next_obs, reward, done, info = env.step(action)
            for key, value in (("obs", obs), ("next_obs", next_obs), ("actions", action), ("rewards", float(reward)),
                               ("dones", bool(done)), ("states", sim_state)):
                episode[key].append(value)
            success = success or bool(info.get("success", False))
            obs = next_obs
            if on_step is not None:
                on_step(env)
        if success:
            writer.add(attempt, episode)
            kept += 1
        else:
            discarded += 1
    if kept:
        writer.finalize(seed, extra_attrs={"source": "teleoperation"})
    else:
        writer.remove_if_empty()
    return {"kept": kept, "discarded": discarded}
