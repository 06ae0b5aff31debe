"""The typed contents of a suite file (docs/suites.md): actions, task order, chains, relations, recoveries,
perturbations and scenarios. Plain frozen dataclasses, built and validated by `conditionnet.suites.loader`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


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
    """One action sentence, its verb and objects; `core` / `approach` label its tree nodes ("" = generic)."""

    text: str
    verb: str
    objects: tuple[str, ...]
    core: str = ""
    approach: str = ""

    @property
    def core_label(self) -> str:
        return self.core or "Core motion"

    @property
    def approach_label(self) -> str:
        return self.approach or f"Approach {self.objects[-1] if self.objects else self.text.split()[-1]}"


@dataclass(frozen=True)
class Relation(_Mapping):
    """The post-state (effect) of `post_of` equals the pre-state (precondition) of `pre_of`."""

    post_of: str
    pre_of: str


@dataclass(frozen=True)
class Recovery(_Mapping):
    """What to do when an action's effect check fails: run `actions` in order, `tries` times at most."""

    name: str
    actions: tuple[str, ...]
    tries: int = 1


@dataclass(frozen=True)
class SuiteTrigger(_Mapping):
    """Fire perturbation `kind` (with `params`) when attempt `nth` of `action` has spent `tick` ticks in `phase`."""

    kind: str
    params: dict[str, Any]
    action: str
    phase: str
    tick: int = 0
    nth: int = 1


@dataclass(frozen=True)
class SuiteExpectation(_Mapping):
    """What a scenario run must show (see `conditionnet.monitor.scenarios.ExpectedOutcome`)."""

    anomalies: tuple[tuple[str, str], ...] = ()
    decision: str | None = None
    next_action: str | None = None
    next_action_if_done: str | None = None
    task_result: str = "finished"
    not_done: tuple[str, ...] = ()


@dataclass(frozen=True)
class SuiteScenario(_Mapping):
    name: str
    description: str
    triggers: tuple[SuiteTrigger, ...] = ()
    expected: SuiteExpectation = SuiteExpectation()


@dataclass(frozen=True)
class Suite:
    """A task: its vocabulary, its order (`task`: the tree's priorities), and what the monitor does with it."""

    name: str
    actions: tuple[SuiteAction, ...]
    task: tuple[str, ...]
    relations: tuple[Relation, ...]
    objects: tuple[str, ...]
    verbs: tuple[str, ...]
    description: str = ""
    source: str = ""
    chains: tuple[tuple[str, ...], ...] = ()
    recoveries: dict[str, Recovery] = field(default_factory=dict)
    perturbations: tuple[str, ...] = ()
    scenarios: tuple[SuiteScenario, ...] = ()
    simulator: str = ""  # the conditionnet.sim scene that runs this task; "" = none (a real robot)
    paraphrases: str = ""  # path of the paraphrase bank; "" = the packaged bank of the suite's name, if any

    @property
    def action_texts(self) -> tuple[str, ...]:
        return tuple(a.text for a in self.actions)

    def action(self, text: str) -> SuiteAction:
        for a in self.actions:
            if a.text == text:
                return a
        raise KeyError(f"suite {self.name!r} has no action {text!r}; its actions are {list(self.action_texts)}")

    def pre_equivalents(self, action: str) -> tuple[str, ...]:
        """Actions whose post-state is the pre-state of `action`."""
        return tuple(r.post_of for r in self.relations if r.pre_of == action)

    def post_equivalents(self, action: str) -> tuple[str, ...]:
        """Actions whose pre-state is the post-state of `action`."""
        return tuple(r.pre_of for r in self.relations if r.post_of == action)

    def chain_of(self, action: str) -> tuple[str, ...]:
        """The chain `action` belongs to (the whole task when the suite declares no chains)."""
        for chain in self.chains:
            if action in chain:
                return chain
        return self.task

    def predecessors(self, actions) -> dict[str, tuple[str, ...]]:
        """Per action, the actions whose effect is its precondition: from the relations where the suite
        has any for it, else the action before it in its chain. A pre-phase halt checks them for a lost
        effect (a dropped object: redo the pick-up)."""
        out = {}
        for a in actions:
            related = tuple(x for x in self.pre_equivalents(a) if x in actions)
            chain = self.chain_of(a)
            before = chain[chain.index(a) - 1 : chain.index(a)] if a in chain and chain.index(a) > 0 else ()
            out[a] = related if self.pre_equivalents(a) else tuple(x for x in before if x in actions)
        return out

    def recoveries_for(self, actions) -> dict[str, Recovery]:
        """The recovery of each of `actions`, its steps limited to `actions`: the declared one, or one
        plain retry for an action the suite gives none (or whose steps are all outside `actions`)."""
        out = {}
        for a in actions:
            declared = self.recoveries.get(a)
            steps = tuple(x for x in declared.actions if x in actions) if declared is not None else ()
            if declared is not None and steps:
                out[a] = Recovery(declared.name, steps, declared.tries)
            else:
                out[a] = Recovery("retry" if declared is not None else f"retry {a}", (a,), 1)
        return out

    def scenario(self, name: str) -> SuiteScenario:
        for s in self.scenarios:
            if s.name == name:
                return s
        names = ", ".join(s.name for s in self.scenarios) or "none"
        raise KeyError(f"unknown scenario {name!r} in suite {self.name!r}; choose one of {names} or 'all'")
