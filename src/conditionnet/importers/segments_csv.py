"""The segments CSV every format shares: one row per action segment, checked cell by cell, every error on
its line (columns in docs/import.md)."""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from conditionnet.datasets.format import PHASES

from .errors import ImportInputError

#: (pre, core, post) as half-open (start, end) frame ranges.
PhaseRanges = tuple[tuple[int, int], tuple[int, int], tuple[int, int]]

RANGE_COLUMNS = ("pre_start", "pre_end", "core_start", "core_end", "post_start", "post_end")
SEGMENT_COLUMNS = (
    "episode",
    "label",
    "action",
    "object1",
    "object2",
    *RANGE_COLUMNS,
    "success",
    "precondition_met",
    "failure",
)
_TRUE = {"1", "true", "yes", "y", "t"}
_FALSE = {"0", "false", "no", "n", "f"}
_FAILURE_RE = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class SegmentRow:
    """One data row of a segments CSV; `line` is its 1-based line in the file (header = line 1)."""

    file: str
    line: int
    episode: str
    label: str | None = None
    action: str | None = None
    object1: str | None = None
    object2: str | None = None
    ranges: PhaseRanges | None = None
    success: bool | None = None
    precondition_met: bool | None = None
    failure: str | None = None

    def error(self, problem: str, fix: str) -> ImportInputError:
        return ImportInputError(self.file, problem, fix, line=self.line)


def parse_bool(value: str, file: str, line: int, column: str) -> bool:
    v = value.strip().lower()
    if v in _TRUE:
        return True
    if v in _FALSE:
        return False
    raise ImportInputError(
        file, f"column {column!r} is {value!r}, outside its range", "write 1 or 0 (true/false)", line
    )


def read_segments_csv(path: str | os.PathLike) -> list[SegmentRow]:
    """Parse and check a segments CSV (columns in docs/import.md); every error names its line."""
    path = Path(path)
    reader = csv.reader(io.StringIO(_read_text(path)))
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise ImportInputError(path, "is empty", f"write a header line: {','.join(SEGMENT_COLUMNS)}", 1) from None
    _check_header(path, header)
    rows: list[SegmentRow] = []
    for line, values in enumerate(reader, start=2):
        if not values or all(not v.strip() for v in values) or values[0].lstrip().startswith("#"):
            continue
        rows.append(_parse_row(path, line, header, values))
    return rows


def rows_by_episode(
    rows: Sequence[SegmentRow],
    known: Iterable[str],
    resolve: Callable[[str], str] | None = None,
    source: str = "the source",
) -> dict[str, list[SegmentRow]]:
    """Rows per episode id; a row naming an episode the source does not have is an error on its line.

    `resolve` turns the spelling a row uses into the importer's episode id (e.g. `place/007` -> `place_7`).
    """
    known = list(known)
    known_set = set(known)
    out: dict[str, list[SegmentRow]] = {}
    for row in rows:
        eid = resolve(row.episode) if resolve else row.episode
        if eid not in known_set:
            sample = ", ".join(known[:5]) + (", ..." if len(known) > 5 else "")
            raise row.error(
                f"episode {row.episode!r} is not in {source}",
                f"use one of the episode names {sample or '(none found)'} or delete the row",
            )
        out.setdefault(eid, []).append(row)
    return out


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise ImportInputError(path, "segments CSV not found", "pass an existing file to --segments")
    try:
        return path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ImportInputError(path, f"cannot read ({exc})", "save the CSV as UTF-8 text") from None


def _check_header(path: Path, header: list[str]) -> None:
    unknown = [h for h in header if h not in SEGMENT_COLUMNS]
    if unknown:
        raise ImportInputError(
            path,
            f"unknown column(s) {', '.join(map(repr, unknown))}",
            f"use only the documented columns {', '.join(SEGMENT_COLUMNS)} (see docs/import.md)",
            1,
        )
    if "episode" not in header:
        raise ImportInputError(path, "has no 'episode' column", "add an 'episode' column naming each row's episode", 1)
    present_ranges = [c for c in RANGE_COLUMNS if c in header]
    if present_ranges and len(present_ranges) != len(RANGE_COLUMNS):
        missing = [c for c in RANGE_COLUMNS if c not in header]
        raise ImportInputError(
            path,
            f"has {', '.join(present_ranges)} but not {', '.join(missing)}",
            "give all six phase columns or none",
            1,
        )


def _parse_row(path: Path, line: int, header: list[str], values: list[str]) -> SegmentRow:
    if len(values) != len(header):
        raise ImportInputError(
            path,
            f"has {len(values)} cells, the header has {len(header)}",
            "give every row one cell per column (empty cells are allowed)",
            line,
        )
    cell = {h: v.strip() for h, v in zip(header, values)}
    if not cell["episode"]:
        raise ImportInputError(path, "empty 'episode' cell", "name the episode this row belongs to", line)
    ranges = _parse_ranges(path, line, cell)
    failure = cell.get("failure") or None
    if failure is not None and not _FAILURE_RE.match(failure):
        raise ImportInputError(
            path,
            f"failure={failure!r} is not a failure kind",
            "use a lowercase identifier such as none, grasp_miss, drop, spill, failure",
            line,
        )
    name = str(path)
    return SegmentRow(
        file=name,
        line=line,
        episode=cell["episode"],
        label=cell.get("label") or None,
        action=" ".join(cell["action"].split()) if cell.get("action") else None,
        object1=cell.get("object1") or None,
        object2=cell.get("object2") or None,
        ranges=ranges,
        success=_optional_bool(cell, "success", name, line),
        precondition_met=_optional_bool(cell, "precondition_met", name, line),
        failure=failure,
    )


def _optional_bool(cell: dict[str, str], column: str, file: str, line: int) -> bool | None:
    return parse_bool(cell[column], file, line, column) if cell.get(column) else None


def _parse_ranges(path: Path, line: int, cell: dict[str, str]) -> PhaseRanges | None:
    """The six phase cells as ranges (None when all are empty), checked for order and overlap."""
    filled = [c for c in RANGE_COLUMNS if cell.get(c)]
    if not filled:
        return None
    if len(filled) != len(RANGE_COLUMNS):
        raise ImportInputError(
            path, f"only {', '.join(filled)} given", "fill all six phase cells or leave all empty", line
        )
    nums = [_frame_index(path, line, c, cell[c]) for c in RANGE_COLUMNS]
    ranges = ((nums[0], nums[1]), (nums[2], nums[3]), (nums[4], nums[5]))
    for (s, e), ph in zip(ranges, PHASES):
        if e <= s:
            raise ImportInputError(
                path,
                f"{ph} phase [{s}, {e}) is empty or reversed",
                f"ranges are half-open: {ph}_end must be greater than {ph}_start",
                line,
            )
    if ranges[0][1] > ranges[1][0] or ranges[1][1] > ranges[2][0]:
        raise ImportInputError(
            path,
            f"phases overlap or are out of order (pre {ranges[0]}, core {ranges[1]}, post {ranges[2]})",
            "order them pre_end <= core_start and core_end <= post_start",
            line,
        )
    return ranges


def _frame_index(path: Path, line: int, column: str, text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise ImportInputError(
            path, f"{column}={text!r} is not a frame index", "write a whole number >= 0", line
        ) from None
    if n < 0:
        raise ImportInputError(path, f"{column}={n} is negative", "frame indices start at 0", line)
    return n
