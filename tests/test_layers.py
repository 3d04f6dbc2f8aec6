"""The layering contract of ``.importlinter`` holds (docs/architecture.md): every import in
mv_bench points down, training and data do not import the robomimic adaptation, and
nothing below the harness imports the harness, the report or an entry point. ``make test``
runs ``lint-imports`` too; this makes ``pytest`` alone notice a broken contract."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_import_points_down():
    # import-linter reads the source (nothing is imported); this tree's mv_bench first
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")]))}
    code = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(no_cache=True, no_logo=True))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout
