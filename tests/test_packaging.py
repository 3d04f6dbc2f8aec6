"""The built wheel carries the whole package: every module and every asset file it loads
(the robot and arena XML, the controller configs, the meshes, the paper's first layer),
with no setuptools warning that a directory of it would be left out, and the licence
files of what it ships."""
import os
import shutil
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE_SUFFIXES = (".pyc", ".nbi", ".nbc")


def _package_files():
    """The files of the source tree's ``mv_bench/``, as paths relative to the root, without caches."""
    files = set()
    for folder, dirs, names in os.walk(os.path.join(ROOT, "mv_bench")):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        files.update(os.path.relpath(os.path.join(folder, n), ROOT).replace(os.sep, "/")
                     for n in names if not n.endswith(CACHE_SUFFIXES))
    return files


def test_the_wheel_carries_every_module_and_asset(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    shutil.copy(os.path.join(ROOT, "setup.py"), source)
    shutil.copy(os.path.join(ROOT, "NOTICE"), source)
    shutil.copytree(os.path.join(ROOT, "mv_bench"), source / "mv_bench",
                    ignore=shutil.ignore_patterns("__pycache__", *(f"*{s}" for s in CACHE_SUFFIXES)))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(tmp_path / "dist"),
                           str(source)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "would be ignored" not in proc.stdout + proc.stderr, (proc.stdout + proc.stderr)[-3000:]
    (wheel,) = (tmp_path / "dist").glob("mv_bench-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    in_wheel = {name for name in names if name.startswith("mv_bench/")}
    expected = _package_files()
    assert any(name.endswith(".stl") for name in expected) and any(name.endswith(".xml") for name in expected)
    assert "mv_bench/training/assets/resnet_conv1_caffe.npy" in expected
    assert expected - in_wheel == set()
    # the licence of the shipped weights, and the notice naming them, are in the wheel's metadata
    metadata = [n for n in names if ".dist-info/" in n]
    for licence in ("NOTICE", "LICENSE-manipulator-learning.txt"):
        assert any(n.endswith("/" + licence) for n in metadata), (licence, metadata)
