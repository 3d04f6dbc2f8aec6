"""Runtime fixes that make robomimic 0.3.0 work on robosuite 1.5 / mujoco 3 / torch >= 2.6.

robomimic 0.3.0 targets robosuite 1.4 and mujoco-py. Rather than fork it, :func:`apply`
patches the few places that break on this stack. Each fix is one small function below,
named after what it fixes; :func:`mv_bench.compat.apply` runs them all once.

Importing this module imports nothing from robomimic; only ``apply()`` does.
"""
import ast
import contextlib
import functools
import importlib.util
import sys
import types
from unittest import mock

import numpy as np



def apply():
    """Patch robomimic in this process. Once per process: :func:`mv_bench.compat.apply`
    is the idempotent entry point."""
    stub_mujoco_py()
    from robomimic.envs.env_robosuite import EnvRobosuite

    honour_camera_depths(EnvRobosuite)
    pass_through_observations(EnvRobosuite)
    camera_obs_for_depth_policies()
    resync_controllers_on_reset_to(EnvRobosuite)
    python_bool_success(EnvRobosuite)
    load_checkpoints_with_numpy()
    keep_existing_experiment_dirs()


def stub_mujoco_py():
    """Make ``import mujoco_py`` work when mujoco-py is not installed.

    ``robomimic/envs/env_robosuite.py`` imports mujoco_py only to name
    ``mujoco_py.builder.MujocoException`` in ``EnvRobosuite.rollout_exceptions``
    (errors that skip a rollout instead of killing training). robosuite 1.5 runs on the
    ``mujoco`` bindings, whose equivalent error is ``mujoco.FatalError``, so the stub
    exposes exactly that. A real, importable mujoco_py is left alone.
    """
    if "mujoco_py" in sys.modules or importlib.util.find_spec("mujoco_py") is not None:
        return
    import mujoco

    builder = types.ModuleType("mujoco_py.builder", "mv_bench stub: MujocoException = mujoco.FatalError")
    builder.MujocoException = mujoco.FatalError
    stub = types.ModuleType("mujoco_py", "mv_bench stub of mujoco_py for robomimic (see mv_bench.compat.robomimic)")
    stub.builder = builder
    sys.modules.update({"mujoco_py": stub, "mujoco_py.builder": builder})


def honour_camera_depths(EnvRobosuite):
    """Let ``camera_depths`` from env_kwargs reach robosuite.

    ``EnvRobosuite.__init__`` overwrites ``camera_depths`` with False before calling
    ``robosuite.make``. The wrapper takes the caller's value out of the kwargs, lets the
    original constructor run with ``robosuite.make`` temporarily swapped for one that puts
    the value back, and records it in ``_init_kwargs`` so ``serialize()`` (the env
    metadata stored in checkpoints) keeps it.
    """
    import robosuite

    original_init = EnvRobosuite.__init__

    @functools.wraps(original_init)
    def __init__(self, env_name, *args, camera_depths=False, **kwargs):
        make = robosuite.make

        def make_with_depths(*make_args, **make_kwargs):
            return make(*make_args, **{**make_kwargs, "camera_depths": camera_depths})

        with mock.patch.object(robosuite, "make", make_with_depths):
            original_init(self, env_name, *args, **kwargs)
        self._init_kwargs["camera_depths"] = camera_depths

    EnvRobosuite.__init__ = __init__


def pass_through_observations(EnvRobosuite):
    """Replace ``EnvRobosuite.get_observation`` so depth and custom keys reach the policy.

    robomimic 0.3.0 keeps only rgb keys, the robot-prefixed keys and ``object-state``
    (which it requires). The replacement returns:

    * every key ObsUtils has a modality for (so any configured low-dim key, e.g. a task's
      own, and image keys such as ``basecam_image``);
    * every ``<cam>_depth`` key, known to ObsUtils or not (so datasets extracted with
      ``dataset_states_to_obs`` keep depth);
    * robomimic's own selection: robot-prefixed keys except ``*proprio-state``, and
      ``object-state`` as ``object`` when the env has it (now optional).

    rgb and depth images from robosuite's cameras are flipped vertically like robomimic
    flips rgb (robosuite renders in OpenGL order, bottom row first); the keys an env lists
    in ``upright_image_keys`` (mv_bench's ``basecam_*``, already row 0 at the top) are
    not. When ``postprocess_visual_obs`` is set, images are processed by their modality
    (CHW float; depth stays in [0, 1]).
    """
    import robomimic.utils.obs_utils as ObsUtils

    def get_observation(self, di=None):
        """Observation dict built from the raw robosuite observations ``di``."""
        if di is None:
            di = self.env._get_observations(force_update=True)
        modalities = ObsUtils.OBS_KEYS_TO_MODALITIES or {}
        robot_prefixes = tuple(robot.robot_model.naming_prefix for robot in self.env.robots)
        upright = getattr(self.env, "upright_image_keys", ())
        ret = {}
        for key, value in di.items():
            modality = modalities.get(key, "depth" if key.endswith("_depth") else None)
            if modality in ("rgb", "depth"):
                ret[key] = value if key in upright else value[::-1]
                if self.postprocess_visual_obs:
                    ret[key] = ObsUtils.process_obs(obs=ret[key], obs_modality=modality)
            elif modality is not None or (key.startswith(robot_prefixes) and not key.endswith("proprio-state")):
                ret[key] = np.array(value)
        if "object-state" in di:
            ret["object"] = np.array(di["object-state"])
        return ret

    EnvRobosuite.get_observation = get_observation


def camera_obs_for_depth_policies():
    """Render camera observations for policies that use depth but no rgb.

    ``FileUtils.get_shape_metadata_from_dataset`` sets ``use_images`` only when an rgb key
    is used, and training rollouts and checkpoint envs are built with
    ``use_image_obs=use_images``, so a depth-only policy got an env without camera
    observations. The wrapper also sets it when a depth key is used.
    """
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils

    original = FileUtils.get_shape_metadata_from_dataset

    @functools.wraps(original)
    def get_shape_metadata_from_dataset(*args, **kwargs):
        shape_meta = original(*args, **kwargs)
        uses_depth = ObsUtils.has_modality("depth", shape_meta["all_obs_keys"])
        shape_meta["use_images"] = shape_meta["use_images"] or uses_depth
        return shape_meta

    FileUtils.get_shape_metadata_from_dataset = get_shape_metadata_from_dataset


def resync_controllers_on_reset_to(EnvRobosuite):
    """Make ``EnvRobosuite.reset_to`` call :func:`mv_bench.data.replay.resync_controllers`
    after loading states."""
    from mv_bench.data.replay import resync_controllers

    original_reset_to = EnvRobosuite.reset_to

    @functools.wraps(original_reset_to)
    def reset_to(self, state):
        obs = original_reset_to(self, state)
        if "states" in state:
            resync_controllers(self.env)
        return obs

    EnvRobosuite.reset_to = reset_to


def python_bool_success(EnvRobosuite):
    """Make ``EnvRobosuite.is_success`` return python bools (robosuite gives numpy bools)."""
    original_is_success = EnvRobosuite.is_success

    @functools.wraps(original_is_success)
    def is_success(self):
        return {key: bool(value) for key, value in original_is_success(self).items()}

    EnvRobosuite.is_success = is_success


def load_checkpoints_with_numpy():
    """Load robomimic checkpoints with :func:`mv_bench.training.checkpoint.load_checkpoint`
    (numpy arrays allowed, nothing else beyond torch's restricted unpickler), mapped to the
    CPU when CUDA is unavailable (``maybe_dict_from_checkpoint`` goes through this too)."""
    import robomimic.utils.file_utils as FileUtils
    import torch

    from mv_bench.training.checkpoint import load_checkpoint

    def load_dict_from_checkpoint(ckpt_path):
        """Checkpoint dict at ``ckpt_path``, mapped to CPU when CUDA is unavailable."""
        return load_checkpoint(ckpt_path, map_location=None if torch.cuda.is_available() else "cpu")

    FileUtils.load_dict_from_checkpoint = load_dict_from_checkpoint


def keep_existing_experiment_dirs():
    """Never prompt when a training run's experiment folder already exists.

    ``TrainUtils.get_exp_dir`` asks ``input()`` whether to delete the folder, which hangs
    a batch job. The prompt is answered "n": robomimic then keeps the old runs and puts
    this run in a new timestamped sub-folder (``<output_dir>/<name>/<YYYYmmddHHMMSS>``),
    so each run gets its own folder and nothing is deleted. Two runs of one experiment
    started within the same second collide and the second fails (exit 1).
    """
    import robomimic.utils.train_utils as TrainUtils

    def input(prompt=""):
        """Answer robomimic's overwrite prompt with "n" without reading stdin."""
        print(prompt + "n (mv_bench: keeping it; this run goes to a new timestamped folder)")
        return "n"

    TrainUtils.input = input


def run_train_script(args) -> bool:
    """Run robomimic's ``scripts/train.py`` unchanged as ``__main__`` with command-line
    arguments ``args``; return whether its training raised.

    The script's ``main`` catches every exception from ``train``, prints it and returns
    normally, so neither its return value nor its exit status tells a failed run. Its
    source is run in two parts: its definitions, then (with ``train`` wrapped to note an
    exception and raise it on) its ``if __name__ == "__main__":`` block."""
    import importlib.util

    spec = importlib.util.find_spec("robomimic.scripts.train")
    tree = ast.parse(spec.loader.get_source(spec.name), spec.origin)
    *definitions, main_block = tree.body
    if not (isinstance(main_block, ast.If) and "__main__" in ast.unparse(main_block.test)):
        raise RuntimeError(f"{spec.origin} does not end with its __main__ block: robomimic changed")
    module = types.ModuleType("__main__")
    module.__dict__.update(__file__=spec.origin, __package__=spec.parent, __builtins__=__builtins__)
    raised = []
    with _as_main(module, [spec.origin, *args]):
        exec(compile(ast.Module(definitions, type_ignores=[]), spec.origin, "exec"), module.__dict__)
        train = module.train

        @functools.wraps(train)
        def noting_train(*args, **kwargs):
            try:
                return train(*args, **kwargs)
            except Exception:
                raised.append(True)
                raise

        module.train = noting_train
        exec(compile(ast.Module([main_block], type_ignores=[]), spec.origin, "exec"), module.__dict__)
    return bool(raised)


@contextlib.contextmanager
def _as_main(module, argv):
    """``module`` as ``sys.modules["__main__"]`` and ``argv`` as ``sys.argv`` (restored after)."""
    saved = sys.modules.get("__main__"), sys.argv
    sys.modules["__main__"], sys.argv = module, list(argv)
    try:
        yield
    finally:
        sys.modules["__main__"], sys.argv = saved
