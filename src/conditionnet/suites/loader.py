"""Reading and validating a suite file. Every error names the file, the key and how to fix it."""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from conditionnet.datasets.format import PHASES

from .schema import Recovery, Relation, Suite, SuiteAction, SuiteExpectation, SuiteScenario, SuiteTrigger

SUITE_DIR = Path(__file__).resolve().parent

TOP_KEYS = (
    "name",
    "description",
    "simulator",
    "paraphrases",
    "objects",
    "verbs",
    "actions",
    "task",
    "chains",
    "relations",
    "recoveries",
    "perturbations",
    "scenarios",
)
ACTION_KEYS = ("text", "verb", "objects", "core", "approach")
TRIGGER_KEYS = ("perturbation", "params", "action", "phase", "tick", "nth")
EXPECTED_KEYS = ("anomalies", "decision", "next_action", "next_action_if_done", "task_result", "not_done")
TASK_RESULTS = ("finished", "finished_with_recovery", "finished_with_failures", "idle", "timeout")
IDLE = "Idle"  # the tree's last branch: what `next_action` names when nothing is feasible


class SuiteError(ValueError):
    """A suite file is malformed; the message names the file, the field and how to fix it."""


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


class _Reader:
    """Validates one suite file's parsed YAML; `fail` raises a SuiteError naming the file and key."""

    def __init__(self, path: Path, data: dict):
        self.path, self.data = path, data
        self.texts: set[str] = set()

    def fail(self, key: str, problem: str, fix: str):
        raise SuiteError(f"{self.path}: {key}: {problem}; {fix}")

    def unknown(self, key: str, entry: dict, known: tuple[str, ...]) -> None:
        extra = sorted(set(entry) - set(known))
        if extra:
            self.fail(key, f"unknown key(s) {extra}", f"use only {', '.join(known)} (docs/suites.md)")

    def items(self, key: str, kind=list):
        value = self.data.get(key)
        if value is None:
            return kind()
        if not isinstance(value, kind):
            self.fail(key, f"expected a {kind.__name__}, got {type(value).__name__}", "see docs/suites.md")
        return value

    def known_action(self, key: str, text) -> str:
        t = _norm(text)
        if t not in self.texts:
            self.fail(key, f"{t!r} is not one of the suite's actions", f"use one of {sorted(self.texts)}")
        return t

    # -- sections --------------------------------------------------------------------------------------
    def actions(self) -> tuple[SuiteAction, ...]:
        out = []
        for i, item in enumerate(self.items("actions")):
            key = f"actions[{i}]"
            if not isinstance(item, dict) or "text" not in item:
                self.fail(key, "needs at least 'text'", "write {text: ..., verb: ..., objects: [...]}")
            self.unknown(key, item, ACTION_KEYS)
            objects = item.get("objects") or []
            objects = [objects] if isinstance(objects, str) else objects
            action = SuiteAction(
                _norm(item["text"]),
                _norm(item.get("verb", "")),
                tuple(_norm(o) for o in objects),
                str(item.get("core", "")),
                str(item.get("approach", "")),
            )
            if action.text in self.texts:
                self.fail(key, f"duplicate text {action.text!r}", "list each action once")
            self.texts.add(action.text)
            out.append(action)
        if not out:
            self.fail("actions", "is empty", "list at least one {text, verb, objects}")
        return tuple(out)

    def task(self) -> tuple[str, ...]:
        task = tuple(self.known_action(f"task[{i}]", t) for i, t in enumerate(self.items("task")))
        if len(set(task)) != len(task):
            self.fail("task", "lists an action twice", "give each action once, highest priority first")
        return task

    def chains(self, task: tuple[str, ...]) -> tuple[tuple[str, ...], ...]:
        chains, seen = [], set()
        for i, chain in enumerate(self.items("chains")):
            if not isinstance(chain, list) or not chain:
                self.fail(f"chains[{i}]", "expected a non-empty list of actions", "write [first, second, ...]")
            names = tuple(self.known_action(f"chains[{i}][{j}]", a) for j, a in enumerate(chain))
            for a in names:
                if a not in task:
                    self.fail(f"chains[{i}]", f"{a!r} is not in 'task'", "add it to task or drop it from the chain")
                if a in seen:
                    self.fail(f"chains[{i}]", f"{a!r} is in two chains", "put each action in one chain")
                seen.add(a)
            chains.append(names)
        return tuple(chains)

    def relations(self) -> tuple[Relation, ...]:
        out = []
        for i, rel in enumerate(self.items("relations")):
            if not isinstance(rel, dict) or "post_of" not in rel or "pre_of" not in rel:
                self.fail(f"relations[{i}]", "needs 'post_of' and 'pre_of'", "write {post_of: A, pre_of: B}")
            self.unknown(f"relations[{i}]", rel, ("post_of", "pre_of"))
            out.append(
                Relation(
                    self.known_action(f"relations[{i}].post_of", rel["post_of"]),
                    self.known_action(f"relations[{i}].pre_of", rel["pre_of"]),
                )
            )
        return tuple(out)

    def recoveries(self) -> dict[str, Recovery]:
        out = {}
        for action, entry in self.items("recoveries", dict).items():
            key = f"recoveries[{action!r}]"
            a = self.known_action(key, action)
            if not isinstance(entry, dict) or "name" not in entry or not entry.get("actions"):
                self.fail(key, "needs 'name' and 'actions'", "write {name: re-grasp, actions: [A, ...], tries: 1}")
            self.unknown(key, entry, ("name", "actions", "tries"))
            tries = entry.get("tries", 1)
            if not isinstance(tries, int) or tries < 1:
                self.fail(f"{key}.tries", f"expected an integer >= 1, got {tries!r}", "give how many times to try")
            steps = tuple(self.known_action(f"{key}.actions[{j}]", x) for j, x in enumerate(entry["actions"]))
            out[a] = Recovery(str(entry["name"]), steps, tries)
        return out

    def perturbations(self) -> tuple[str, ...]:
        kinds = tuple(str(k) for k in self.items("perturbations"))
        if len(set(kinds)) != len(kinds):
            self.fail("perturbations", "lists a kind twice", "give each perturbation kind once")
        return kinds

    def scenarios(self, perturbations: tuple[str, ...]) -> tuple[SuiteScenario, ...]:
        out, names = [], set()
        for i, entry in enumerate(self.items("scenarios")):
            key = f"scenarios[{i}]"
            if not isinstance(entry, dict) or "name" not in entry:
                self.fail(key, "needs 'name'", "write {name: ..., description: ..., triggers: [...], expected: {...}}")
            self.unknown(key, entry, ("name", "description", "triggers", "expected"))
            if entry["name"] in names:
                self.fail(f"{key}.name", f"duplicate scenario {entry['name']!r}", "give each scenario its own name")
            names.add(entry["name"])
            triggers = tuple(
                self.trigger(f"{key}.triggers[{j}]", t, perturbations)
                for j, t in enumerate(entry.get("triggers") or [])
            )
            expected = self.expected(f"{key}.expected", entry.get("expected") or {})
            out.append(SuiteScenario(str(entry["name"]), str(entry.get("description", "")), triggers, expected))
        return tuple(out)

    def trigger(self, key: str, entry, perturbations: tuple[str, ...]) -> SuiteTrigger:
        if not isinstance(entry, dict) or not {"perturbation", "action", "phase"} <= set(entry):
            self.fail(
                key, "needs 'perturbation', 'action' and 'phase'", "write {perturbation: K, action: A, phase: pre}"
            )
        self.unknown(key, entry, TRIGGER_KEYS)
        kind = str(entry["perturbation"])
        if kind not in perturbations:
            self.fail(f"{key}.perturbation", f"{kind!r} is not in 'perturbations'", f"use one of {list(perturbations)}")
        if entry["phase"] not in PHASES:
            self.fail(f"{key}.phase", f"{entry['phase']!r} is not a phase", f"use one of {', '.join(PHASES)}")
        params = entry.get("params") or {}
        if not isinstance(params, dict):
            self.fail(f"{key}.params", "expected a mapping", "write {name: value, ...}")
        for field_name in ("tick", "nth"):
            value = entry.get(field_name, 0 if field_name == "tick" else 1)
            if not isinstance(value, int) or value < (0 if field_name == "tick" else 1):
                self.fail(f"{key}.{field_name}", f"expected a non-negative integer, got {value!r}", "give a tick count")
        return SuiteTrigger(
            kind,
            {k: _tuples(v) for k, v in params.items()},
            self.known_action(f"{key}.action", entry["action"]),
            str(entry["phase"]),
            int(entry.get("tick", 0)),
            int(entry.get("nth", 1)),
        )

    def expected(self, key: str, entry) -> SuiteExpectation:
        if not isinstance(entry, dict):
            self.fail(key, "expected a mapping", f"write {{{', '.join(EXPECTED_KEYS)}}}")
        self.unknown(key, entry, EXPECTED_KEYS)
        anomalies = []
        for j, pair in enumerate(entry.get("anomalies") or []):
            if not isinstance(pair, list) or len(pair) != 2 or pair[1] not in ("pre", "post"):
                self.fail(f"{key}.anomalies[{j}]", f"got {pair!r}", "write [action, phase] with phase pre or post")
            anomalies.append((self.known_action(f"{key}.anomalies[{j}]", pair[0]), str(pair[1])))
        result = entry.get("task_result", "finished")
        if result not in TASK_RESULTS:
            self.fail(f"{key}.task_result", f"{result!r} is not a task result", f"use one of {', '.join(TASK_RESULTS)}")
        not_done = tuple(
            self.known_action(f"{key}.not_done[{j}]", a) for j, a in enumerate(entry.get("not_done") or [])
        )
        decision = entry.get("decision")
        return SuiteExpectation(
            anomalies=tuple(anomalies),
            decision=None if decision is None else str(decision),
            next_action=self.next_action(f"{key}.next_action", entry.get("next_action")),
            next_action_if_done=self.next_action(f"{key}.next_action_if_done", entry.get("next_action_if_done")),
            task_result=result,
            not_done=not_done,
        )

    def next_action(self, key: str, value) -> str | None:
        if value is None or value == IDLE:
            return value
        return self.known_action(key, value)


def _tuples(value):
    """YAML lists as tuples, so parameters compare and hash like the ones written in code."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _read(path: Path) -> dict:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise SuiteError(f"{path}: invalid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise SuiteError(f"{path}: expected a mapping with name, actions, task (docs/suites.md)")
    for key in ("name", "actions", "task"):
        if key not in data:
            raise SuiteError(f"{path}: missing field '{key}'; add it (docs/suites.md)")
    extra = sorted(set(data) - set(TOP_KEYS))
    if extra:
        raise SuiteError(f"{path}: unknown key(s) {extra}; a suite file has {', '.join(TOP_KEYS)} (docs/suites.md)")
    return data


def _paraphrases(path: Path, data: dict) -> str:
    value = data.get("paraphrases")
    if not value:
        return ""
    bank = Path(str(value))
    bank = bank if bank.is_absolute() else path.parent / bank
    if not bank.is_file():
        raise SuiteError(
            f"{path}: paraphrases: {bank} does not exist; write one with "
            f"`conditionnet data paraphrases --suite {path} --out {bank}` or drop the key"
        )
    return str(bank)


def load_suite(name_or_path: str | os.PathLike) -> Suite:
    """Load a packaged suite by name or a suite YAML file by path, validating every field."""
    path = _resolve(name_or_path)
    data = _read(path)
    r = _Reader(path, data)
    actions = r.actions()
    task = r.task()
    perturbations = r.perturbations()
    return Suite(
        name=str(data["name"]),
        actions=actions,
        task=task,
        relations=r.relations(),
        objects=tuple(_norm(o) for o in (data.get("objects") or sorted({o for a in actions for o in a.objects}))),
        verbs=tuple(_norm(v) for v in (data.get("verbs") or sorted({a.verb for a in actions if a.verb}))),
        description=str(data.get("description", "")),
        source=str(path),
        chains=r.chains(task),
        recoveries=r.recoveries(),
        perturbations=perturbations,
        scenarios=r.scenarios(perturbations),
        simulator=str(data.get("simulator") or ""),
        paraphrases=_paraphrases(path, data),
    )
