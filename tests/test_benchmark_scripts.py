"""The speed benchmarks still run against the package as it is: each is started as `make
bench` starts it, cut down to a few steps, and must print its ratio line. (Their figures
are not checked here: timings belong to the scripts' own output, on a quiet machine.)"""
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_script(name, *args, timeout=300):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_train_throughput_prints_the_ensemble_speed_up():
    out = run_script("train_throughput.py", "--steps", "1", "--rounds", "1", "--warmup", "0", "--samples", "128",
                     "--members", "2", "--batch", "8", "--device", "cpu")
    assert re.search(r"speed-up of the batched ensemble \(loop\) over 2 sequential members: [0-9.]+x", out), out


def test_step_throughput_prints_the_ratio_and_the_floor_multiple():
    out = run_script("step_throughput.py", "--steps", "3", "--rounds", "1", "--tasks", "lift")
    lines = [line for line in out.splitlines() if line.startswith("lift")]
    assert len(lines) == 2, out  # one line per clock
    for line in lines:
        assert re.search(r"ratio +[0-9.]+x \( *[0-9.]+x beside the floor\)", line), line
        assert re.search(r"= [0-9.]+x floor", line), line
