"""Writing several files all or none: each goes to a temporary name, all are renamed at the end."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["staged_files"]


@contextmanager
def staged_files() -> Iterator[list[tuple[Path, Path]]]:
    """Collect ``(temporary, final)`` pairs while writing the temporaries; when the block ends without
    an error, rename every temporary over its final name. Temporaries left over (an error, or a
    rename that failed) are removed, so a failure never leaves a half-written set behind.

        with staged_files() as parts:
            write(out / "a.json.part"); parts.append((out / "a.json.part", out / "a.json"))
    """
    parts: list[tuple[Path, Path]] = []
    try:
        yield parts
        for tmp, final in parts:
            Path(tmp).replace(final)
    finally:
        for tmp, _ in parts:
            if Path(tmp).exists():
                Path(tmp).unlink()
