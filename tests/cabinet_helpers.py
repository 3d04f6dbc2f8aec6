"""What the MVDoor and MVDrawer tests share: both are ``CabinetEnv`` s, one front joint each."""
import numpy as np


def run_handle_expert(env, expert_cls, joint_key, mode="grasp", expert_seed=0):
    """One episode of ``expert_cls`` (a ``HandleExpert``) from ``env.reset()``. Returns
    (the last info, the front joint's value ``obs[joint_key]`` after every step, the expert)."""
    obs = env.reset()
    expert = expert_cls(env, np.random.default_rng(expert_seed), mode=mode)
    expert.reset(obs)
    info, values = {"success": False}, []
    for _ in range(env.horizon):
        action, _ = expert.act(obs)
        obs, _, done, info = env.step(action)
        values.append(float(np.ravel(obs[joint_key])[0]))
        if done:
            break
    return info, np.array(values), expert


def check_task_specifics(env, env_cls, joint_key):
    """What a fresh cabinet task ``env``'s spaces hold beyond every task's
    (tests/test_tasks_common.py checks that they are the same in both views): 7-dim
    actions, 120 steps, the handle's pose and the front's joint among the privileged
    observations."""
    assert isinstance(env, env_cls)
    obs = env.reset()
    assert env.action_dim == 7 and env.horizon == 120
    for key in ("handle_pos", "handle_quat", joint_key, "base_pose"):
        assert key in obs
