"""Task suites: an action vocabulary, a task order and pre/post relations, declared in YAML (no torch).

suite = load_suite("bartending")           # packaged suites/bartending.yaml
suite = load_suite("path/to/my_suite.yaml")
suite.relations[0].post_of, suite.relations[0].pre_of
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

SUITE_DIR = Path(__file__).resolve().parent


class SuiteError(ValueError):
    """A suite file is malformed; the message names the file, the field and how to fix it."""


class _Mapping:
    """Read fields as attributes or as keys (`a.text` or `a["text"]`), like the YAML they came from."""

    def __getitem__(self, key: str):
        try:
            return getattr(self, key)
        except AttributeError:
            raise KeyError(key) from None

    def get(self, key: str, default=None):
        return getattr(self, key, default)


@dataclass(frozen=True)
class SuiteAction(_Mapping):
    text: str
    verb: str
    objects: tuple[str, ...]


@dataclass(frozen=True)
class Relation(_Mapping):
    """The post-state (effect) of `post_of` equals the pre-state (precondition) of `pre_of`."""

    post_of: str
    pre_of: str


@dataclass(frozen=True)
class Suite:
    name: str
    actions: tuple[SuiteAction, ...]
    task: tuple[str, ...]
    relations: tuple[Relation, ...]
    objects: tuple[str, ...]
    verbs: tuple[str, ...]
    description: str = ""
    source: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def action_texts(self) -> tuple[str, ...]:
        return tuple(a.text for a in self.actions)

    def pre_equivalents(self, action: str) -> tuple[str, ...]:
        """Actions whose post-state is the pre-state of `action`."""
        return tuple(r.post_of for r in self.relations if r.pre_of == action)

    def post_equivalents(self, action: str) -> tuple[str, ...]:
        """Actions whose pre-state is the post-state of `action`."""
        return tuple(r.pre_of for r in self.relations if r.post_of == action)


def available_suites() -> list[str]:
    return sorted(p.stem for p in SUITE_DIR.glob("*.yaml"))


def _norm(text) -> str:
    return " ".join(str(text).lower().split())


def _resolve(name_or_path: str | os.PathLike) -> Path:
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        if not candidate.exists():
            raise FileNotFoundError(f"suite file {candidate} does not exist")
        return candidate
    packaged = SUITE_DIR / f"{name_or_path}.yaml"
    if not packaged.exists():
        raise SuiteError(
            f"unknown suite {str(name_or_path)!r}: packaged suites are {', '.join(available_suites())}; "
            "or pass the path of a suite .yaml file"
        )
    return packaged


def load_suite(name_or_path: str | os.PathLike) -> Suite:
    """Load a packaged suite by name or a suite YAML file by path, validating every field."""
    path = _resolve(name_or_path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise SuiteError(f"{path}: invalid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise SuiteError(f"{path}: expected a mapping with name, actions, task, relations")
    for key in ("name", "actions", "task"):
        if key not in data:
            raise SuiteError(f"{path}: missing field '{key}'")
    actions = []
    for i, item in enumerate(data["actions"] or []):
        if not isinstance(item, dict) or "text" not in item:
            raise SuiteError(f"{path}: actions[{i}] needs at least 'text' (and 'verb', 'objects')")
        objects = item.get("objects") or []
        if isinstance(objects, str):
            objects = [objects]
        actions.append(SuiteAction(_norm(item["text"]), _norm(item.get("verb", "")), tuple(_norm(o) for o in objects)))
    if not actions:
        raise SuiteError(f"{path}: 'actions' is empty; list at least one {{text, verb, objects}}")
    texts = {a.text for a in actions}
    if len(texts) != len(actions):
        raise SuiteError(f"{path}: 'actions' has duplicate texts")
    task = tuple(_norm(t) for t in (data.get("task") or []))
    for i, t in enumerate(task):
        if t not in texts:
            raise SuiteError(f"{path}: task[{i}] {t!r} is not one of the suite's actions")
    relations = []
    for i, rel in enumerate(data.get("relations") or []):
        if not isinstance(rel, dict) or "post_of" not in rel or "pre_of" not in rel:
            raise SuiteError(f"{path}: relations[{i}] needs 'post_of' and 'pre_of'")
        r = Relation(_norm(rel["post_of"]), _norm(rel["pre_of"]))
        for side in ("post_of", "pre_of"):
            if getattr(r, side) not in texts:
                raise SuiteError(
                    f"{path}: relations[{i}].{side} {getattr(r, side)!r} is not one of the suite's actions"
                )
        relations.append(r)
    objects = tuple(_norm(o) for o in (data.get("objects") or sorted({o for a in actions for o in a.objects})))
    verbs = tuple(_norm(v) for v in (data.get("verbs") or sorted({a.verb for a in actions if a.verb})))
    known = {"name", "actions", "task", "relations", "objects", "verbs", "description"}
    return Suite(
        name=str(data["name"]),
        actions=tuple(actions),
        task=task,
        relations=tuple(relations),
        objects=objects,
        verbs=verbs,
        description=str(data.get("description", "")),
        source=str(path),
        extra={k: v for k, v in data.items() if k not in known},
    )


__all__ = ["Relation", "Suite", "SuiteAction", "SuiteError", "available_suites", "load_suite"]
