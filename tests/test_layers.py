"""Every import of the extension runs down its layers.

``rigs`` (rig data) < ``core`` (Blender-free algorithms) < ``addon`` (Blender glue) <
``operators`` (thin operators) < the top (the package root's registration and ``cli.py``).
Each ``.py`` file's imports are read with :mod:`ast`, those inside functions included, and
resolved to the package's own modules (relative imports and ``depth_mocap.*``); one that names
a higher layer than its file's is an upward import.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "depth_mocap"
LAYERS = ("rigs", "core", "addon", "operators")  # lowest first; anything else is the top
PACKAGE_FILES = ("__init__.py", "cli.py")
PACKAGE_DIRS = LAYERS


def layer_rank(module: tuple[str, ...]) -> int:
    """0 for ``rigs`` up to 3 for ``operators``; 4 for the top (the root package, ``cli``)."""
    return LAYERS.index(module[0]) if module and module[0] in LAYERS else len(LAYERS)


def layer_name(rank: int) -> str:
    return LAYERS[rank] if rank < len(LAYERS) else "top"


def imported_modules(source: str, module: tuple[str, ...], is_package: bool):
    """(line, imported module as a path inside the package) for each of ``source``'s own imports.

    ``module`` is the file's module inside the package (``("core", "motion", "bvh")``; ``()``
    for the root ``__init__.py``). Imports of other distributions are left out.
    """
    here = module if is_package else module[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                if node.level - 1 > len(here):
                    raise ValueError(f"line {node.lineno}: relative import beyond the package root")
                base = here[:len(here) - (node.level - 1)]
                if node.module:
                    yield node.lineno, base + tuple(node.module.split("."))
                else:  # from . import x: x may be a module of base
                    for alias in node.names:
                        yield node.lineno, base + (alias.name,)
            elif node.module and node.module.split(".")[0] == PACKAGE:
                yield node.lineno, tuple(node.module.split(".")[1:])
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == PACKAGE:
                    yield node.lineno, tuple(alias.name.split(".")[1:])


def upward_imports(root: Path) -> list[str]:
    """``file:line: layer imports module (layer)`` for every upward import under ``root``."""
    files = [root / f for f in PACKAGE_FILES if (root / f).is_file()]
    for d in PACKAGE_DIRS:
        files += sorted(p for p in (root / d).rglob("*.py") if "__pycache__" not in p.parts)
    found = []
    for path in files:
        parts = path.relative_to(root).with_suffix("").parts
        is_package = parts[-1] == "__init__"
        module = parts[:-1] if is_package else parts
        rank = layer_rank(module)
        for line, target in imported_modules(path.read_text(encoding="utf-8"), module, is_package):
            if layer_rank(target) > rank:
                found.append(f"{path.relative_to(root)}:{line}: {layer_name(rank)} imports "
                             f"{'.'.join((PACKAGE, *target))} ({layer_name(layer_rank(target))})")
    return found


def test_no_import_runs_up_the_layers():
    found = upward_imports(ROOT)
    assert not found, ("imports that run up the layers rigs < core < addon < operators < top "
                       "(move the code that needs them up, or what they import down):\n" + "\n".join(found))


def test_every_layer_is_scanned():
    for d in PACKAGE_DIRS:
        assert any((ROOT / d).rglob("*.py")), f"no .py files under {d}/: the layer list is out of date"
    assert layer_rank(("core", "motion")) == 1 and layer_rank(("cli",)) == 4 and layer_rank(()) == 4


def test_upward_imports_are_found_at_module_and_function_level(tmp_path):
    files = {
        "__init__.py": "def register():\n    from .operators import track\n",
        "cli.py": "from .core import errors\nfrom . import register\n",
        "rigs/__init__.py": "",
        "rigs/human.py": "from ..core import vecmath\n",
        "core/__init__.py": "",
        "core/errors.py": "import numpy\nfrom depth_mocap.rigs import human\n",
        "core/motion/__init__.py": "from .. import errors\n",
        "core/motion/bvh.py": "def f():\n    import depth_mocap.addon.api\n",
        "addon/__init__.py": "",
        "addon/api.py": "from ..core import errors\n\n\ndef g():\n    from .. import cli\n",
        "operators/__init__.py": "",
        "operators/track.py": "from ..addon import api\nfrom ..cli import main\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert upward_imports(tmp_path) == [
        "rigs/human.py:1: rigs imports depth_mocap.core (core)",
        "core/motion/bvh.py:2: core imports depth_mocap.addon.api (addon)",
        "addon/api.py:5: addon imports depth_mocap.cli (top)",
        "operators/track.py:2: operators imports depth_mocap.cli (top)",
    ]
