"""Task suites: a task declared in YAML (no torch): its actions, their order and chains, the pre/post
relations, the recovery of each action's failed effect, the perturbations and scenarios it supports.

suite = load_suite("bartending")           # packaged suites/bartending.yaml
suite = load_suite("path/to/my_suite.yaml")
suite.task, suite.relations[0].post_of, suite.recoveries_for(suite.task), suite.scenarios

The schema is documented in docs/suites.md.
"""

from .loader import IDLE, SUITE_DIR, TASK_RESULTS, SuiteError, available_suites, load_suite
from .schema import Recovery, Relation, Suite, SuiteAction, SuiteExpectation, SuiteScenario, SuiteTrigger

__all__ = [
    "IDLE",
    "SUITE_DIR",
    "TASK_RESULTS",
    "Recovery",
    "Relation",
    "Suite",
    "SuiteAction",
    "SuiteError",
    "SuiteExpectation",
    "SuiteScenario",
    "SuiteTrigger",
    "available_suites",
    "load_suite",
]
