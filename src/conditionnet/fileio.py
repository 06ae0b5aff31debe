"""Atomic file writes: readers see the old file or the complete new one, never a torn write.

The one implementation used by datasets, feature caches, checkpoints, configs, reports and plots.
Torch-free, so the simulator and the dataset tools can use it too.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside `path`; on a clean exit it replaces `path`, on an error it is removed.

    `suffix` keeps writers that choose a format by extension happy (e.g. ".png" for matplotlib/PIL).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{suffix}", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; outputs are meant to be shared like the data
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def share_tree(folder: str | os.PathLike) -> None:
    """Make `folder` and everything under it readable by every user (folders 0755, files 0644): a folder made
    with mkdtemp is 0700, and written outputs are meant to be shared like the data (and packaged)."""
    folder = Path(folder)
    for f in folder.rglob("*"):
        f.chmod(0o755 if f.is_dir() else 0o644)
    folder.chmod(0o755)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json_atomic(path: str | os.PathLike, data: Any, indent: int = 2) -> Path:
    return write_text_atomic(path, json.dumps(data, indent=indent) + "\n")


def save_figure_atomic(fig, path: str | os.PathLike, dpi: int) -> Path:
    """Write a matplotlib figure as PNG atomically (a half-written file never replaces the old one), then
    free it; the caller lays it out first."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return Path(path)
