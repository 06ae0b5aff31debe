"""Text utilities: the paraphrase bank used for training-time action augmentation."""

from .paraphrases import ParaphraseBank, VerbFrame, load_paraphrase_bank

__all__ = ["ParaphraseBank", "VerbFrame", "load_paraphrase_bank"]
