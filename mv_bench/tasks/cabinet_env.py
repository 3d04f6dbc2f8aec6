"""What MVDoor and MVDrawer share: a cabinet fixed in the world with one moving front (a
hinged door or a drawer) and its handle, and an arm that starts in a box.

A subclass names its front (``front_name``: the body ``<front_name>``, its handle body
``<front_name>_handle`` and its joint ``front_joint``), builds it in ``_add_front``, and
defines ``progress()`` (0 closed, 1 at the success threshold) and ``_check_success``.
"""
from __future__ import annotations

import numpy as np
from robosuite.utils.observables import sensor

from mv_bench.tasks import cabinet
from mv_bench.tasks.base import MVEnv, policy_horizon
from mv_bench.tasks.scene import START_EEF_R_B

#: the arm's start: centre and half sizes of the box the grip site is drawn from (base
#: frame B, metres: the paper's 12 x 5 x 5 cm); the hand points down (``START_EEF_R_B``)
START_BOX_CENTRE_B = np.array([0.46, -0.05, 0.93])
START_BOX_HALF_B = np.array([0.06, 0.025, 0.025])


class CabinetEnv(MVEnv):
    """Base of the cabinet tasks; see the module docstring."""

    demo_horizon = 120
    default_horizon = policy_horizon(demo_horizon)
    success_hold_time = 0.5
    success_reward = 2.5
    carcass: cabinet.Carcass
    front_name: str
    front_joint: str

    @property
    def task_object_bodies(self) -> tuple:
        """The handle (first: its frame is the object frame) and the front it is fixed to."""
        return (f"{self.front_name}_handle", self.front_name)

    # --- scene -----------------------------------------------------------------------------
    def _load_scene(self, arena):
        cabinet.add_carcass(arena.worldbody, "cabinet", self.carcass)
        self._add_front(arena.worldbody)
        cabinet.exclude_contacts_with_world(arena, self.front_name)
        cabinet.exclude_contacts_with_world(arena, f"{self.front_name}_handle")
        return []

    def _add_front(self, worldbody) -> None:
        raise NotImplementedError

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model
        self.front_body_id = m.body_name2id(self.front_name)
        self.handle_body_id = m.body_name2id(f"{self.front_name}_handle")
        self.front_qpos_addr = m.get_joint_qpos_addr(self.front_joint)
        self.front_qvel_addr = m.get_joint_qvel_addr(self.front_joint)
        self.handle_geoms = [m.geom_id2name(g) for g in range(m.ngeom)
                             if m.geom_bodyid[g] == self.handle_body_id and m.geom_contype[g] != 0]

    # --- initial-state randomisation ---------------------------------------------------------
    def _prepare_robot_start(self):
        q_centre = self.start_arm_qpos(START_BOX_CENTRE_B, START_EEF_R_B)
        pos = START_BOX_CENTRE_B + self.rng.uniform(-START_BOX_HALF_B, START_BOX_HALF_B)
        self.robots[0].init_qpos = self.arm_qpos_for_eef(pos, START_EEF_R_B, q_start=q_centre, iters=200)

    def _randomize_episode(self):
        self.set_front_position(0.0)

    # --- state access ---------------------------------------------------------------------------
    def front_position(self) -> float:
        """The front's joint position (radians for a door, metres for a drawer), 0 closed."""
        return float(self.sim.data.qpos[self.front_qpos_addr])

    def set_front_position(self, value: float) -> None:
        """Put the front at ``value``, at rest; calls ``sim.forward()``."""
        self.sim.data.qpos[self.front_qpos_addr] = value
        self.sim.data.qvel[self.front_qvel_addr] = 0.0
        self.sim.forward()

    def handle_pos(self) -> np.ndarray:
        """World position of the handle bar's centre."""
        return np.array(self.sim.data.body_xpos[self.handle_body_id])

    def progress(self) -> float:
        """How far the front is towards success: 0 closed, 1 at the threshold."""
        raise NotImplementedError

    # --- reward and observations ------------------------------------------------------------------
    def reward(self, action=None) -> float:
        """Reach the handle (1 - tanh(10 d)), touch it (+0.25), grasp it (+0.25), open the
        front (+ progress, clipped to [0, 1]); 2.5 on success; scaled to ``reward_scale``."""
        if self._check_success():
            reward = 2.5
        elif self.reward_shaping:
            gripper = self.robots[0].gripper["right"]
            reward = 1.0 - np.tanh(10.0 * self.grip_site_distance(self.handle_pos()))
            if self.check_contact(gripper, self.handle_geoms):
                reward += 0.25
                if self._check_grasp(gripper=gripper, object_geoms=self.handle_geoms):
                    reward += 0.25
            reward += float(np.clip(self.progress(), 0.0, 1.0))
        else:
            reward = 0.0
        return self.scaled_reward(reward)

    def _object_sensors(self):
        sensors = self._body_pose_sensors("handle", "handle_body_id")

        def front(obs_cache):
            return np.array([self.front_position()])

        front.__name__ = self.front_sensor_name
        return sensors + [sensor(modality="object")(front)]
