"""mv_bench: a multiview robot-manipulation benchmark on robosuite, MuJoCo and robomimic.

Every dependency that has broken this stack is pinned here, and only here.
"""
from setuptools import find_packages, setup

# The stack measured to work together (see README, "Why these pins").
PINNED = [
    "robosuite==1.5.2",  # robot/base API we build on
    "mujoco==3.3.7",  # mujoco 4.x makes robosuite 1.5.2 assert on joint types at reset
    "robomimic==0.3.0",  # only release on PyPI; adapted by mv_bench.compat.robomimic
    "torch==2.14.1",  # lies on this machine's disk; any other version pulls gigabytes
    "torchvision==0.29.1",  # matching torchvision (robomimic imports it)
    "numpy==1.26.4",  # robosuite 1.5.2 / numba settle on numpy 1.26
]
# The optional Ray backend of ``mv-bench run`` (``pip install -e .[ray]``), pinned to the
# release its tests ran on.
RAY = ["ray==2.61.0"]
# ``mv-bench export --format lerobot``: parquet and MP4 writing, pinned to the releases its
# output was checked with by LeRobot 0.7.1 (which itself asks for av 15 and pyarrow >= 21).
EXPORT = ["pyarrow==21.0.0", "av==15.1.0"]

setup(
    name="mv_bench",
    version="0.1.0",
    description="Multiview manipulation benchmark: mobile-base robots, arc-sampled views, robomimic pipelines",
    python_requires=">=3.11,<3.12",
    packages=find_packages(include=["mv_bench", "mv_bench.*"]),
    package_data={
        "mv_bench": [
            "robots/assets/*.xml",
            "robots/assets/*.json",
            "robots/assets/meshes/*.stl",
            "tasks/assets/*.xml",
            # the paper's first layer (MIT, STARS Laboratory 2021; see NOTICE) and its licence
            "training/assets/*.npy",
            "training/assets/*.txt",
        ]
    },
    license_files=["NOTICE", "mv_bench/training/assets/LICENSE-manipulator-learning.txt"],
    install_requires=PINNED + EXPORT + ["gymnasium", "h5py", "imageio", "matplotlib", "numba", "tqdm"],
    extras_require={
        # import-linter: `lint-imports` checks the layering contract (.importlinter); moto's S3
        # server stands in for a storage in tests/test_storage*.py
        "test": ["pytest", "import-linter==2.18", "moto[server]==5.2.7"],
        "ray": RAY,
    },
    entry_points={"console_scripts": ["mv-bench=mv_bench.cli:main"]},
)
