"""The suite file: schema, relations, agreement with the simulator's skill library; torch-free imports."""

import subprocess
import sys

import pytest

from conditionnet.suites import SuiteError, load_suite


def test_bartending_suite_schema():
    suite = load_suite("bartending")
    assert suite.name == "bartending"
    assert suite.task == (
        "pick up bottle",
        "pour juice into cup",
        "place bottle on table",
        "pick up cloth",
        "wipe table",
        "place cloth on table",
    )
    assert set(suite.verbs) == {"pick up", "pour", "place", "wipe"}
    assert set(suite.objects) == {"bottle", "juice", "cup", "table", "cloth"}
    pour = next(a for a in suite.actions if a.text == "pour juice into cup")
    assert pour.verb == "pour" and pour.objects == ("juice", "cup")
    rel = {(r.post_of, r.pre_of) for r in suite.relations}
    assert ("place bottle on table", "pick up bottle") in rel
    assert ("pick up bottle", "pour juice into cup") in rel
    assert suite.pre_equivalents("pour juice into cup") == ("pick up bottle",)
    assert pour["text"] == pour.text and suite.relations[0]["post_of"] == suite.relations[0].post_of


def test_suite_matches_skill_library():
    from conditionnet.sim import SkillLibrary, parse_action

    suite = load_suite("bartending")
    assert tuple(suite.task) == SkillLibrary.ACTIONS
    for action in suite.actions:
        verb, objects = parse_action(action.text)
        assert (verb, objects) == (action.verb, action.objects)


def test_suite_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\nactions:\n  - {text: pick up cup}\ntask: [pick up cup]\n"
        "relations:\n  - {post_of: pick up cup, pre_of: drink}\n"
    )
    with pytest.raises(SuiteError, match=r"relations\[0\]\.pre_of"):
        load_suite(bad)
    with pytest.raises(SuiteError, match="unknown suite"):
        load_suite("no-such-suite")


def test_sim_and_suites_import_without_torch_or_pybullet():
    code = (
        "import sys, conditionnet.sim, conditionnet.sim.generate, conditionnet.sim.preview, conditionnet.suites\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
        "assert 'pybullet' not in sys.modules, 'pybullet imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
