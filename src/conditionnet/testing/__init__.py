"""Test doubles and tiny data for tests, benchmarks and examples; nothing here is for real training.

from conditionnet.testing import HashTextEncoder, SyntheticTokens, write_toy_dataset
"""

from .doubles import HashTextEncoder, SyntheticTokens
from .toy import TINY_MODEL, PatchColorEncoder, write_toy_dataset

__all__ = ["TINY_MODEL", "HashTextEncoder", "PatchColorEncoder", "SyntheticTokens", "write_toy_dataset"]
