"""ConditionNET: configuration and model."""

from .configuration_conditionnet import ConditionNetConfig
from .modeling_conditionnet import ConditionNet

__all__ = ["ConditionNet", "ConditionNetConfig"]
