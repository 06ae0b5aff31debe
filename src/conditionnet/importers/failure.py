"""FINO-Net's FAILURE dataset (Baxter robot; place, pour, push, put in, put on).

Layout (see docs/import.md):

    SRC/imgs_awb/<action>/<bag>/*.png      frames of one execution ("bag"), sorted by name
    SRC/imgs_awb/<action>/<bag>/*.txt      one timestamp file per frame (seconds, one number), optional
    SRC/annotation/<action>.csv            `name,label[,start]`: label 1 = failure, 0 = success; `start` (the
                                           failure's time, read by FINO-Net's notebook) is kept in the episode's extra

The annotation file may also be `annotation/<action>_annotation.txt` (the name in FINO-Net's annotation.zip)
or `imgs_awb/<action>/annotation.txt` (where FINO-Net's notebook reads it). A `name` like `7` or `7_xyz`
names bag folder `7` (FINO-Net's notebook takes the part before the first underscore).
"""

from __future__ import annotations

import csv
from pathlib import Path

from .errors import ImportInputError
from .frames import iter_images, list_images, natural_key
from .plans import CameraSource, EpisodePlan, PlannedSegment, segment_from_row, thirds
from .report import ImportReport
from .segments_csv import read_segments_csv, rows_by_episode
from .timing import estimate_fps

CAMERA = "rgb"
#: The paper's action templates, per FAILURE action folder; O1/O2 are filled from the segments CSV.
TEMPLATES = {
    "place": "place {o1} on {o2}",
    "pour": "pour balls into {o1}",
    "push": "push {o1}",
    "put_on": "put {o1} on {o2}",
    "put_in": "put {o1} in {o2}",
}
#: Object names used when no segments CSV names them (said in a warning).
PLACEHOLDERS = {
    "place": ("object", "surface"),
    "pour": ("container", None),
    "push": ("object", None),
    "put_on": ("object", "surface"),
    "put_in": ("object", "container"),
}


def _annotation_file(src: Path, action: str) -> Path | None:
    for candidate in (
        src / "annotation" / f"{action}.csv",
        src / "annotation" / f"{action}_annotation.txt",
        src / "annotation" / f"{action}_annotation.csv",
        src / "imgs_awb" / action / "annotation.txt",
    ):
        if candidate.is_file():
            return candidate
    return None


def _read_annotation(path: Path) -> dict[str, tuple[int, int, float | None]]:
    """bag name -> (label, line, failure start time if the file has FINO-Net's `start` column)."""
    with open(path, newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ImportInputError(path, "is empty", "write the header `name,label` and one row per bag", 1)
    header = [h.strip().lower() for h in rows[0]]
    if "name" not in header or "label" not in header:
        raise ImportInputError(
            path, f"header {rows[0]} lacks 'name' and 'label'", "start the file with `name,label`", 1
        )
    i_name, i_label = header.index("name"), header.index("label")
    i_start = header.index("start") if "start" in header else None
    out: dict[str, tuple[int, int, float | None]] = {}
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) <= max(i_name, i_label):
            raise ImportInputError(path, f"row {row} has too few cells", "write `name,label` on every line", line)
        name = row[i_name].strip().split("_")[0]
        try:
            label = int(row[i_label].strip())
        except ValueError:
            label = -1
        if label not in (0, 1):
            raise ImportInputError(
                path,
                f"label {row[i_label].strip()!r} for bag {name!r} is outside its range",
                "write 1 for a failure or 0 for a success",
                line,
            )
        key = str(int(name)) if name.isdigit() else name
        if key in out:
            raise ImportInputError(
                path, f"bag {key!r} is annotated twice (first on line {out[key][1]})", "keep one row per bag", line
            )
        start = None
        if i_start is not None and len(row) > i_start and row[i_start].strip():
            try:
                start = float(row[i_start])
            except ValueError:
                raise ImportInputError(
                    path, f"start {row[i_start]!r} is not a time", "write the failure time in seconds", line
                ) from None
        out[key] = (label, line, start)
    return out


def _timestamps(bag: Path, n_frames: int) -> list[float] | None:
    files = sorted((p for p in bag.iterdir() if p.suffix.lower() == ".txt"), key=lambda p: natural_key(p.name))
    if not files:
        return None
    if len(files) != n_frames:
        raise ImportInputError(
            bag,
            f"has {n_frames} frames but {len(files)} timestamp files",
            "give every frame one .txt timestamp file (or remove all of them)",
        )
    out = []
    for f in files:
        try:
            out.append(float(f.read_text().strip().split()[0]))
        except (ValueError, IndexError, OSError):
            raise ImportInputError(
                f, "timestamp file does not hold a number", "write the frame's time in seconds"
            ) from None
    if any(b < a for a, b in zip(out, out[1:])):
        raise ImportInputError(
            bag, "timestamps go backwards in file-name order", "name frames so that sorting by name sorts by time"
        )
    return out


def episode_id(action: str, bag: str) -> str:
    return f"{action}_{bag}"


def _resolve(name: str) -> str:
    """CSV episode cell: `place_7`, `place/7` or `place/007` -> `place_7`."""
    if "/" in name:
        action, bag = name.split("/", 1)
    elif "_" in name:
        action, bag = name.rsplit("_", 1)
    else:
        return name
    return episode_id(action, str(int(bag)) if bag.isdigit() else bag)


def plan(src: Path, segments_csv: Path | None, report: ImportReport) -> tuple[list[EpisodePlan], float | None]:
    root = src / "imgs_awb"
    if not root.is_dir():
        raise ImportInputError(root, "folder not found", "pass the FAILURE root that holds imgs_awb/ and annotation/")
    plans: list[EpisodePlan] = []
    for action_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        action = action_dir.name
        ann = _annotation_file(src, action)
        if ann is None:
            report.skip(
                f"imgs_awb/{action}",
                f"no annotation file (looked for annotation/{action}.csv, "
                f"annotation/{action}_annotation.txt, imgs_awb/{action}/annotation.txt)",
            )
            continue
        labels = _read_annotation(ann)
        bags = sorted((p for p in action_dir.iterdir() if p.is_dir()), key=lambda p: natural_key(p.name))
        seen = set()
        for bag_dir in bags:
            bag = str(int(bag_dir.name)) if bag_dir.name.isdigit() else bag_dir.name
            if bag not in labels:
                report.skip(f"imgs_awb/{action}/{bag_dir.name}", f"bag has no row in {ann}")
                continue
            seen.add(bag)
            frames = list_images(bag_dir)
            if not frames:
                report.skip(f"imgs_awb/{action}/{bag_dir.name}", "no image files")
                continue
            ts = _timestamps(bag_dir, len(frames))
            label, line, fail_start = labels[bag]
            plans.append(
                EpisodePlan(
                    episode_id=episode_id(action, bag),
                    source=str(bag_dir),
                    cameras={CAMERA: CameraSource(str(bag_dir), lambda fr=frames: iter_images(fr))},
                    num_frames=len(frames),
                    segments=[],
                    timestamps=ts,
                    source_fps=estimate_fps(ts) if ts else None,
                    extra={
                        "action_folder": action,
                        "bag": bag,
                        "failure_label": label,
                        "annotation": f"{ann}:{line}",
                        "failure_start_time": fail_start,
                    },
                )
            )
        for bag in sorted(set(labels) - seen, key=natural_key):
            report.skip(f"{ann}:{labels[bag][1]}", f"bag {bag!r} has no folder imgs_awb/{action}/{bag}")

    rows = (
        rows_by_episode(
            read_segments_csv(segments_csv),
            [p.episode_id for p in plans],
            _resolve,
            f"{root} (episode names are <action>_<bag>)",
        )
        if segments_csv
        else {}
    )
    placeholder_used = False
    for p in plans:
        action = p.extra["action_folder"]
        success = p.extra["failure_label"] == 0
        template = TEMPLATES.get(action)
        default = thirds(0, p.num_frames)
        if p.episode_id in rows:
            for row in rows[p.episode_id]:
                if row.success is not None and row.success != success:
                    raise row.error(
                        f"success={int(row.success)} contradicts {p.extra['annotation']} "
                        f"(label {p.extra['failure_label']}: {'success' if success else 'failure'})",
                        "leave 'success' empty (the annotation decides) or correct one of the two files",
                    )
                text = None
                if not row.action and template:
                    if row.object1 is None or ("{o2}" in template and row.object2 is None):
                        raise row.error(
                            f"template {template!r} needs object1" + (" and object2" if "{o2}" in template else ""),
                            "fill the object column(s) or give the whole 'action' text",
                        )
                    text = template.format(o1=row.object1, o2=row.object2)
                elif not row.action:
                    text = action.replace("_", " ")
                seg = segment_from_row(row, text, default, success)
                p.segments.append(seg)
        else:
            if default is None:
                report.skip(p.episode_id, f"only {p.num_frames} frame(s): too few to split in thirds")
                continue
            o1, o2 = PLACEHOLDERS.get(action, ("object", "surface"))
            text = template.format(o1=o1, o2=o2) if template else action.replace("_", " ")
            placeholder_used = True
            p.segments.append(
                PlannedSegment(
                    action=text,
                    ranges=default,
                    success=success,
                    failure="none" if success else "failure",
                    origin_file=p.extra["annotation"].rsplit(":", 1)[0],
                    origin_line=int(p.extra["annotation"].rsplit(":", 1)[1]),
                )
            )
    if placeholder_used:
        report.warn(
            "no --segments row for some executions: their pre phase is the first third and their post phase the "
            "last third of the frames (FINO-Net's own sampling), and object names are placeholders "
            "('place object on surface'); give a segments CSV with object1/object2 and phase boundaries"
        )
    return [p for p in plans if p.segments], 30.0
