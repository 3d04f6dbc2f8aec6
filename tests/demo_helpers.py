"""Small real datasets for the tests: a few MVDoor episodes of a proportional reach."""
import numpy as np

REACH_POINT_B = np.array([0.5, 0.0, 0.35])  # metres, base frame: in front of the cabinet


def write_reach_dataset(path, demos, steps, target_B=None, gripper=None, saturate=False, counts=()):
    """Write ``demos`` MVDoor multiview episodes of ``steps`` steps (reset seeds 0..demos-1)
    to ``path``: the grip site driven towards ``target_B(expert, obs)`` (base frame,
    metres; default the fixed point :data:`REACH_POINT_B`) by a proportional command,
    8 per metre of error (normalised action units), or ``Expert.position_command``'s
    saturated one with ``saturate``; the gripper command ``gripper(obs, target)``
    (default open). Returns ``path``."""
    from mv_bench.data.dataset import DatasetWriter, env_meta
    from mv_bench.experts import run_episode
    from mv_bench.experts.base import Expert
    from mv_bench.tasks import make_env

    class Reach(Expert):
        def _plan(self, obs):
            eef = obs["robot0_base_to_eef_pos"]
            target = REACH_POINT_B if target_B is None else target_B(self, obs)
            arm = np.zeros(self.action_dim - 1)
            arm[:3] = self.position_command(eef, target) if saturate else 8.0 * (target - eef)
            return arm, (-1.0 if gripper is None else gripper(obs, target))

    env = make_env("door", view="multiview", seed=0, horizon=steps)
    writer = DatasetWriter(path, env_meta(env))
    for i in range(demos):
        _, _, episode = run_episode(env, Reach(env, np.random.default_rng(i)), seed=i, record=True)
        writer.add(i, episode)
    env.close()
    writer.finalize(seed=0, counts=list(counts))
    return path
