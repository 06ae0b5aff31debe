"""The import report: what was imported, skipped and why, every warning; written as DIR/import_report.json."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

REPORT_FILE = "import_report.json"


@dataclass
class ImportReport:
    format: str
    source: str
    imported: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    resize_rule: str = ""
    stopped: str | None = None  # the error that ended an incomplete import

    def skip(self, item: str, reason: str) -> None:
        self.skipped.append({"item": item, "reason": reason})
        log.debug("skipped %s: %s", item, reason)  # printed with the summary

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)
            log.debug(message)  # printed with the summary

    def to_json(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "source": self.source,
            "resize_rule": self.resize_rule,
            "imported": self.imported,
            "skipped": self.skipped,
            "warnings": self.warnings,
            "stopped": self.stopped,
        }

    def summary(self) -> str:
        segs = sum(e["segments"] for e in self.imported)
        frames = sum(e["frames"] for e in self.imported)
        lines = [
            f"imported {len(self.imported)} episode(s), {segs} segment(s), {frames} frame(s) per camera "
            f"from {self.source} ({self.format})"
        ]
        if self.skipped:
            lines.append(f"skipped {len(self.skipped)}:")
            lines += [f"  {s['item']}: {s['reason']}" for s in self.skipped]
        if self.warnings:
            lines.append(f"warnings {len(self.warnings)}:")
            lines += [f"  {w}" for w in self.warnings]
        return "\n".join(lines)
