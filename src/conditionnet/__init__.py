"""ConditionNET: learn the preconditions and effects of robot actions and monitor their execution."""

__version__ = "0.1.0"
