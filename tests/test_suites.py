"""A task is data: a non-bartending suite file (a 3-action kitchen task, no simulator) is enough to build
and draw its tree, run the monitor, its scenarios and LiveMonitor on it, start its paraphrase bank and read
its swap relations; malformed suite files stop with the file, the key and the fix."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from conditionnet.cli import main
from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED
from conditionnet.monitor import LiveMonitor
from conditionnet.monitor.bt import render_tree, suite_tree
from conditionnet.monitor.condition_sources import OracleSource, one_hot
from conditionnet.monitor.runner import run_scenario
from conditionnet.monitor.scenarios import suite_scenarios
from conditionnet.monitor.summary import pass_rate_markdown
from conditionnet.suites import SuiteError, load_suite

KITCHEN = """\
name: kitchen
description: take a spoon out of a drawer
objects: [drawer, spoon]
actions:
  - {text: open drawer, verb: open, objects: [drawer], core: Pull handle}
  - {text: take spoon from drawer, verb: take, objects: [spoon, drawer]}
  - {text: close drawer, verb: close, objects: [drawer]}
task: [open drawer, take spoon from drawer, close drawer]
chains:
  - [open drawer, take spoon from drawer, close drawer]
relations:
  - {post_of: open drawer, pre_of: take spoon from drawer}
  - {post_of: take spoon from drawer, pre_of: close drawer}
recoveries:
  take spoon from drawer: {name: re-grasp spoon, actions: [take spoon from drawer], tries: 2}
perturbations: [offset_next_grasp, remove_object]
scenarios:
  - name: nominal
    description: the kitchen task undisturbed
  - name: spoon_grasp_fail
    description: the first spoon grasp misses
    triggers:
      - {perturbation: offset_next_grasp, action: take spoon from drawer, phase: pre, tick: 0}
    expected:
      anomalies: [[take spoon from drawer, post]]
      decision: re-grasp spoon
      next_action: take spoon from drawer
      task_result: finished_with_recovery
"""
TASK = ("open drawer", "take spoon from drawer", "close drawer")


@pytest.fixture
def kitchen_file(tmp_path) -> Path:
    path = tmp_path / "kitchen.yaml"
    path.write_text(KITCHEN, encoding="utf-8")
    return path


class _Skill:
    """pre -> core -> post -> done, a few ticks each; the effect happens at the end of the core motion."""

    def __init__(self, world: KitchenWorld, action: str):
        self.world, self.action, self.phase, self._t = world, action, "pre", 0

    def step(self) -> None:
        self.world.idle_step()
        if self.phase == "done":
            return
        self._t += 1
        if self._t >= 6:
            if self.phase == "core":
                self.world.complete(self.action)
            self.phase, self._t = {"pre": "core", "core": "post", "post": "done"}[self.phase], 0

    def cancel(self) -> None:
        self.phase = "done"


class KitchenWorld:
    """A robot world for the kitchen suite without pixels: two facts and a grasp that can be armed to miss."""

    fps = 10.0

    def __init__(self, suite):
        self.suite, self.actions, self.ticks = suite, suite.task, 0
        self.open, self.spoon_held, self.miss = False, False, False

    def start(self, action: str) -> _Skill:
        return _Skill(self, action)

    def idle_step(self) -> None:
        self.ticks += 1

    def complete(self, action: str) -> None:
        if action == TASK[0]:
            self.open = True
        elif action == TASK[1] and self.open:
            self.spoon_held, self.miss = not self.miss, False
        elif action == TASK[2]:
            self.open = False

    def measure(self, actions):
        table = {
            TASK[0]: (not self.open and not self.spoon_held, self.open),
            TASK[1]: (self.open and not self.spoon_held, self.spoon_held),
            TASK[2]: (self.open and self.spoon_held, not self.open and self.spoon_held),
        }
        return {a: EFFECT if table[a][1] else PRECONDITION if table[a][0] else UNSATISFIED for a in actions}

    def render(self):
        return None

    def apply(self, perturbation) -> None:
        if perturbation.kind == "offset_next_grasp":
            self.miss = True

    def close(self) -> None:
        pass


def test_kitchen_suite_loads_with_its_order_chains_relations_and_recoveries(kitchen_file):
    suite = load_suite(kitchen_file)
    assert suite.task == TASK and suite.simulator == "" and suite.chains == (TASK,)
    rec = suite.recoveries_for(suite.task)
    assert (rec[TASK[1]].name, rec[TASK[1]].actions, rec[TASK[1]].tries) == ("re-grasp spoon", (TASK[1],), 2)
    assert rec[TASK[0]].name == "retry open drawer" and rec[TASK[0]].tries == 1
    assert suite.predecessors(suite.task) == {TASK[0]: (), TASK[1]: (TASK[0],), TASK[2]: (TASK[1],)}
    assert suite.recoveries_for((TASK[0],)) == {TASK[0]: rec[TASK[0]]}


def test_kitchen_tree_is_built_and_rendered_from_the_suite(kitchen_file, tmp_path):
    root = suite_tree(load_suite(kitchen_file))
    assert [c.name for c in root.children] == [*TASK, "Idle"]
    out = render_tree(root, tmp_path / "tree")
    text = out["text"]
    assert "Recovery: re-grasp spoon (try 2)" in text and "Pull handle" in text and "Approach drawer" in text
    assert "bottle" not in text
    assert Path(out["txt"]).read_text(encoding="utf-8").strip() == text.strip()


def test_monitor_tree_cli_draws_any_suite_and_scenarios_need_a_simulator(kitchen_file, tmp_path, capsys):
    assert main(["monitor", "--tree", "--suite", str(kitchen_file), "--out", str(tmp_path / "t")]) == 0
    printed = capsys.readouterr().out
    assert "take spoon from drawer" in printed and (tmp_path / "t" / "behavior_tree.txt").exists()
    assert main(["monitor", "--list", "--suite", str(kitchen_file)]) == 0
    assert "spoon_grasp_fail" in capsys.readouterr().out
    assert main(["monitor", "--oracle", "--suite", str(kitchen_file), "--out", str(tmp_path / "m")]) == 2
    assert "has no simulator" in capsys.readouterr().err


def test_kitchen_scenarios_run_on_the_robots_world_with_the_suite_recovery(kitchen_file):
    suite = load_suite(kitchen_file)
    assert list(suite_scenarios(suite)) == ["nominal", "spoon_grasp_fail"]
    results = []
    for name in ("nominal", "spoon_grasp_fail"):
        world = KitchenWorld(suite)
        res = run_scenario(None, name, None, oracle=True, world=world, source=OracleSource(TASK), video=False)
        assert res.passed, (name, res.problems)
        assert res.done == list(TASK)
        results.append(res)
    assert res.decision is not None and "re-grasp spoon" in res.decision
    # the pass-rate table takes "expected anomaly detected" from each result's own expectation
    rows = {
        line.split("|")[1].strip(): line.split("|")[5].strip() for line in pass_rate_markdown(results).splitlines()[2:4]
    }
    assert rows == {"nominal": "-", "spoon_grasp_fail": "1/1"}


def test_live_monitor_feasible_actions_follow_the_kitchen_task(kitchen_file):
    suite = load_suite(kitchen_file)
    live = LiveMonitor(suite.task, predecessors=suite.predecessors(suite.task))

    def frame(**labels):
        return one_hot([labels.get(a, UNSATISFIED) for a in TASK], confidence=0.9)

    ev = live.observe(frame(**{TASK[0]: PRECONDITION}))
    assert ev.feasible == (TASK[0],)
    live.skill_started(TASK[0])
    for _ in range(3):
        live.observe(frame(**{TASK[0]: PRECONDITION}))
    live.phase_changed("core")
    live.phase_changed("post")
    for _ in range(3):
        ev = live.observe(frame(**{TASK[0]: EFFECT, TASK[1]: PRECONDITION}))
    live.skill_finished()
    assert TASK[0] in live.done and live.feasible() == (TASK[1],)
    live.skill_started(TASK[1])
    fired = [a for _ in range(8) for a in live.observe(frame(**{TASK[0]: EFFECT})).anomalies]
    assert [(a.action, a.phase, a.kind) for a in fired] == [(TASK[1], "pre", "precondition violated")]
    live.skill_finished()
    assert TASK[1] in live.blocked and live.feasible() == ()


def test_starter_bank_covers_the_suite_and_the_meaning_check_applies(kitchen_file, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from conditionnet.text import load_paraphrase_bank

    bank_file = tmp_path / "kitchen_bank.yaml"
    assert main(["data", "paraphrases", "--suite", str(kitchen_file), "--out", str(bank_file)]) == 0
    assert main(["data", "paraphrases", "--suite", str(kitchen_file), "--out", str(bank_file)]) == 2
    assert "--force" in capsys.readouterr().err
    kitchen_file.write_text(KITCHEN + "paraphrases: kitchen_bank.yaml\n", encoding="utf-8")
    bank = load_paraphrase_bank(str(kitchen_file))  # the suite file leads to its bank
    assert bank is not None and all(bank.covers(a) for a in TASK)
    assert "shut the {0}" in bank.options("close drawer")[0]
    rng = np.random.default_rng(0)
    assert {bank.sample("open drawer", rng) for _ in range(40)} >= {"open drawer", "open the drawer"}

    class Encoder:  # "shut" lands far from "close"; every other wording embeds alike
        def encode(self, texts):
            return torch.tensor([[0.0, 1.0] if "shut" in t else [1.0, 0.0] for t in texts])

    packaged = load_paraphrase_bank(load_suite("bartending").source)  # the packaged suite names its bank
    assert packaged is not None and packaged.name == "bartending" and len(packaged.frames) >= 4

    checked = bank.checked(Encoder(), TASK)
    assert "shut the {0}" not in checked.options("close drawer")[0]
    assert any("shut" in v for v in checked.dropped["verb:close {0}"])


def test_swap_relations_come_from_the_suite_file(kitchen_file):
    pytest.importorskip("torch")
    from conditionnet.training.data import load_relations

    rel = load_relations(str(kitchen_file))
    assert rel.pairs == {(TASK[0], TASK[1]), (TASK[1], TASK[2])}
    assert sorted((o.kind, o.action) for o in rel.options(TASK[1])) == [("backward", TASK[0]), ("forward", TASK[2])]
    kitchen_file.write_text(KITCHEN.replace("pre_of: close drawer", "pre_of: wash spoon"), encoding="utf-8")
    with pytest.raises(SuiteError, match=r"relations\[1\]\.pre_of"):  # a broken suite file stops training
        load_relations(str(kitchen_file))


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ("colour: red\n", r"unknown key\(s\) \['colour'\]"),
        (
            "recoveries:\n  open drawer: {name: x, actions: [wash spoon]}\n",
            r"recoveries\['open drawer'\]\.actions\[0\]",
        ),
        ("recoveries:\n  open drawer: {name: x, actions: [open drawer], tries: 0}\n", r"\.tries: expected an integer"),
        ("chains:\n  - [open drawer]\n  - [open drawer]\n", r"chains\[1\]: 'open drawer' is in two chains"),
        (
            "scenarios:\n  - {name: s, triggers: [{perturbation: push_arm, action: open drawer, phase: pre}]}\n",
            r"scenarios\[0\]\.triggers\[0\]\.perturbation: 'push_arm' is not in 'perturbations'",
        ),
        (
            "scenarios:\n  - {name: s, triggers: [{perturbation: remove_object, action: open drawer, phase: approach}]}\n",
            r"triggers\[0\]\.phase: 'approach' is not a phase",
        ),
        ("scenarios:\n  - {name: s, expected: {task_result: done}}\n", r"expected\.task_result: 'done'"),
        ("scenarios:\n  - {name: s, expected: {next_action: wash spoon}}\n", r"expected\.next_action: 'wash spoon'"),
    ],
)
def test_malformed_suites_name_the_file_the_key_and_the_fix(tmp_path, patch, message):
    base = re.sub(r"(?ms)^(chains|recoveries|perturbations|scenarios):.*?(?=^\w|\Z)", "", KITCHEN)
    path = tmp_path / "bad.yaml"
    path.write_text(base + "perturbations: [remove_object]\n" + patch, encoding="utf-8")
    with pytest.raises(SuiteError, match=message) as err:
        load_suite(path)
    assert str(path) in str(err.value) and ";" in str(err.value)  # the problem, then the fix


def test_bad_perturbation_parameters_name_the_scenario(kitchen_file):
    from conditionnet.monitor.scenarios import suite_scenarios

    text = KITCHEN.replace("phase: pre, tick: 0}", "phase: pre, tick: 0, params: {force: [1, 2, 3]}}")
    kitchen_file.write_text(text, encoding="utf-8")
    with pytest.raises(SuiteError, match=r"scenarios\['spoon_grasp_fail'\]\.triggers\[0\]\.params"):
        suite_scenarios(load_suite(kitchen_file))


def _action_strings_outside(suite: str, allowed) -> list[str]:
    src = Path(__file__).resolve().parents[1] / "src" / "conditionnet"
    actions = load_suite(suite).task
    found = []
    for path in sorted(p for p in src.rglob("*") if p.is_file()):
        rel = path.relative_to(src)
        if "__pycache__" in rel.parts or allowed(rel.parts):
            continue
        lines = path.read_bytes().decode("utf-8", errors="replace").splitlines()
        found += [f"{rel}:{n}: {a!r}" for n, line in enumerate(lines, 1) for a in actions if a in line]
    return found


def test_only_a_suite_and_its_own_simulator_name_its_actions():
    """The bartending actions appear only in suites/, the bartending simulator (sim/ less sim/tabletop/) and
    the shipped bartending model's card; the tabletop ones only in suites/ and sim/tabletop/. The rest
    (test doubles and toy data included) reads the suite, so another task needs no code change."""
    bartending = _action_strings_outside(
        "bartending",
        lambda parts: (
            parts[0] == "suites"
            or (parts[0] == "sim" and parts[1:2] != ("tabletop",))
            or parts[:2] == ("pretrained", "bartending")
        ),
    )
    assert not bartending, "bartending action strings outside their suite and simulator:\n" + "\n".join(bartending)
    tabletop = _action_strings_outside(
        "tabletop", lambda parts: parts[0] == "suites" or parts[:2] == ("sim", "tabletop")
    )
    assert not tabletop, "tabletop action strings outside their suite and simulator:\n" + "\n".join(tabletop)
