"""core is a library (the command line, Blender and scripts use it): the errors it raises name the
API's settings, never one front end's flags. The command line adds its flags itself
(cli.SETTING_FLAGS from the error's ``setting``)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "core"
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]+")
#: pip's own flags in an install hint are not ours
ALLOWED = re.compile(r"pip install")


def _flag_messages():
    for p in sorted(CORE.rglob("*.py")):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Raise) and node.exc is not None:
                for c in ast.walk(node.exc):
                    if isinstance(c, ast.Constant) and isinstance(c.value, str) and FLAG.search(c.value) \
                            and not ALLOWED.search(c.value):
                        yield f"{p.relative_to(CORE.parent)}:{node.lineno}: {c.value.strip()[:90]!r}"


def test_core_errors_name_no_command_line_flags():
    found = list(_flag_messages())
    assert not found, "core errors naming command-line flags (name the setting instead):\n" + "\n".join(found)


def test_the_scan_finds_a_flag():
    assert FLAG.search("pass --overwrite") and not FLAG.search("x--y") and not FLAG.search("a -- b")
