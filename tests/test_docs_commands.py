"""The commands the READMEs and docs give run from a clean clone alone: none of them
names a path outside the repository (such as ``../shared``, which a user does not have)."""
import glob
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = ["README.md", *glob.glob("docs/*.md", root_dir=ROOT), *glob.glob("results/reference/*/README.md", root_dir=ROOT)]
FENCE = re.compile(r"```[a-z]*\n(.*?)```", re.S)
COMMAND = re.compile(r"^(?:\.venv/bin/)?(?:mv-bench|make|python|PYTHONPATH=\S+ python)\b")


def _commands(path: str) -> list:
    """The command lines of ``path``: those of its fenced code blocks and inline code
    spans that start with mv-bench, make or python, their comments cut off."""
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        text = f.read()
    lines = [line for block in FENCE.findall(text) for line in block.splitlines()]
    lines += re.findall(r"`([^`\n]+)`", FENCE.sub("", text))
    return [line.split("#")[0].strip() for line in lines if COMMAND.match(line.strip())]


def test_no_documented_command_needs_a_path_outside_the_repository():
    commands = {path: _commands(path) for path in DOCS}
    assert sum(map(len, commands.values())) > 30  # the READMEs' and docs' commands were found
    offenders = [(path, line) for path, lines in commands.items() for line in lines if "../" in line]
    assert offenders == []
