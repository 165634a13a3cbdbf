"""docs/thesis.md names code that exists: every ``path.py: Name`` cell of its tables imports.

The map from the thesis's equations to the code is only useful while its names are right. Each
table row's code cell holds one or more references in backticks, ``core/kin/dls.py: damped_solve``
(a module path from the repository root, then a name in it, dotted for a class's attribute:
``core/fit/track.py: DenseTracker._sample``); this test imports each module as part of the
``depth_mocap`` package and looks each name up, so a rename or a move that leaves the page behind
fails here, saying which row to fix.
"""
from __future__ import annotations

import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "thesis.md"
PACKAGE = "depth_mocap"
#: a code reference: `core/kin/dls.py: damped_solve` (module path, then a dotted name)
REFERENCE = re.compile(r"`((?:[a-z_][a-z0-9_]*/)*[a-z_][a-z0-9_]*\.py): ([A-Za-z_][A-Za-z0-9_.]*)`")
#: the chapters the page maps, each a heading of its own
CHAPTERS = ("Ch. 3", "Ch. 4", "Ch. 5", "Ch. 6", "Ch. 7")


def table_references(text: str) -> list[tuple[int, str, str]]:
    """(line number, module path, name) of every code reference in a table row of ``text``."""
    refs = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.lstrip().startswith("|"):
            refs += [(number, path, name) for path, name in REFERENCE.findall(line)]
    return refs


def resolve(path: str, name: str):
    """The object ``name`` (dotted) of the package module at ``path`` (``core/kin/dls.py``)."""
    parts = path[:-len(".py")].split("/")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    obj = importlib.import_module(".".join([PACKAGE, *parts]))
    for attr in name.split("."):
        obj = getattr(obj, attr)
    return obj


def test_the_page_maps_every_chapter():
    text = PAGE.read_text(encoding="utf-8")
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    for chapter in CHAPTERS:
        assert any(chapter in h for h in headings), f"docs/thesis.md has no '## ... {chapter} ...' heading"
    # a table per chapter, with code in it: the check below is not vacuous
    assert len(table_references(text)) >= 100


def test_every_named_module_and_object_exists():
    text = PAGE.read_text(encoding="utf-8")
    missing = []
    for number, path, name in table_references(text):
        if not (ROOT / path).is_file():
            missing.append(f"docs/thesis.md:{number}: {path} is not a file of the repository")
            continue
        try:
            resolve(path, name)
        except (ImportError, AttributeError) as exc:
            missing.append(f"docs/thesis.md:{number}: `{path}: {name}` does not resolve ({exc})")
    assert not missing, "fix these rows of docs/thesis.md:\n" + "\n".join(missing)
