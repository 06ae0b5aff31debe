"""Fixtures more than one test module uses."""

import pytest

from conditionnet.text import load_paraphrase_bank


@pytest.fixture(scope="session")
def bank():
    """The packaged bartending paraphrase bank (read-only: a ParaphraseBank is frozen)."""
    return load_paraphrase_bank("bartending")
