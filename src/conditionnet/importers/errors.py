"""The one exception every importer raises for bad input; `conditionnet.scripts.data` prints it for the CLI."""

from __future__ import annotations

import os


class ImportInputError(Exception):
    """Bad import input. The message names the file (and line), what is wrong and how to fix it."""

    def __init__(self, file: str | os.PathLike, problem: str, fix: str, line: int | None = None):
        self.file = str(file)
        self.line = line
        self.problem = problem
        self.fix = fix
        where = f"{self.file}:{line}" if line is not None else self.file
        super().__init__(f"{where}: {problem} -> fix: {fix}")
