"""What the MVDoor and MVDrawer tests share: both are ``CabinetEnv`` s, one front joint each."""
import numpy as np
import robosuite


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


def check_builds_in_both_views_with_identical_spaces(env_name, env_cls, joint_key):
    """``env_name`` builds in both views with the same action and observation spaces, the
    policy's image keys and the task's privileged keys among them."""
    specs = {}
    for view in ("fixed", "multiview"):
        e = robosuite.make(env_name, robots="MVPanda", view=view, seed=0)
        assert isinstance(e, env_cls)
        obs = e.reset()
        low, high = e.action_spec
        specs[view] = (e.action_dim, low.tolist(), high.tolist(),
                       {k: (np.shape(v), np.asarray(v).dtype) for k, v in obs.items()})
        assert e.action_dim == 7 and e.horizon == 120
        assert obs["basecam_image"].shape == (48, 64, 3) and obs["basecam_image"].dtype == np.uint8
        assert obs["basecam_depth"].shape == (48, 64, 1)
        for key in ("handle_pos", "handle_quat", joint_key, "base_pose"):
            assert key in obs
        e.close()
    assert specs["fixed"] == specs["multiview"]
