"""Text utilities: the paraphrase bank used for training-time action augmentation, and a starter bank
for a new suite from its vocabulary."""

from .paraphrases import ParaphraseBank, VerbFrame, load_paraphrase_bank
from .starter import VocabularyAction, check_covers, dump_bank, starter_bank

__all__ = [
    "ParaphraseBank",
    "VerbFrame",
    "VocabularyAction",
    "check_covers",
    "dump_bank",
    "load_paraphrase_bank",
    "starter_bank",
]
