"""The held-out phrasing files (configs/texts/*.yaml) are out of training and usable by evaluate."""

import re
from pathlib import Path

import pytest
import yaml

from conditionnet.evaluation.texts import load_texts

ROOT = Path(__file__).resolve().parents[1]
BANK = ROOT / "src" / "conditionnet" / "suites" / "paraphrases" / "bartending.yaml"
HELDOUT = ROOT / "configs" / "texts" / "heldout_bartending.yaml"


def bank_can_generate(sentence: str, bank: dict) -> bool:
    objects = {o for name, variants in bank["objects"].items() for o in (name, *variants)}
    for verb in bank["verbs"]:
        for template in (verb["template"], *verb["variants"]):
            pattern = "^" + re.sub(r"\\\{\d\\\}", "(.+)", re.escape(template)) + "$"
            m = re.match(pattern, sentence)
            if m and all(g in objects for g in m.groups()):
                return True
    return False


def test_heldout_phrasings_are_sentences_the_training_bank_cannot_make():
    bank = yaml.safe_load(BANK.read_text())
    assert bank_can_generate("grab the towel", bank)  # the check itself finds bank sentences
    texts = load_texts(
        HELDOUT, [a["text"] for a in yaml.safe_load((BANK.parent.parent / "bartending.yaml").read_text())["actions"]]
    )
    assert len(texts) == 6 and all(len(v) >= 4 for v in texts.values())
    assert [s for v in texts.values() for s in v if bank_can_generate(s, bank)] == []


BANK_HOLDOUT = ROOT / "configs" / "texts" / "bank_holdout_bartending.yaml"


FRESH = ROOT / "configs" / "texts" / "fresh_bartending.yaml"
DEV = ROOT / "configs" / "texts" / "dev_bartending.yaml"


BLIND2 = ROOT / "configs" / "texts" / "blind2_bartending.yaml"
DEV_MOTION = ROOT / "configs" / "texts" / "dev_motion_bartending.yaml"
BLIND3 = ROOT / "configs" / "texts" / "blind3_bartending.yaml"
NORMALISER_BANK = BANK.parent / "bartending_normaliser.yaml"
FILES = [(HELDOUT, 4), (BANK_HOLDOUT, 4), (FRESH, 7), (DEV, 7), (BLIND2, 7), (DEV_MOTION, 8), (BLIND3, 8)]
FILE_IDS = ["written", "bank_holdout", "fresh", "dev", "blind2", "dev_motion", "blind3"]


def as_dict(bank) -> dict:
    """The YAML shape `bank_can_generate` reads, of a loaded (possibly extended) bank."""
    return {
        "objects": {k: list(vs[1:]) for k, vs in bank.objects.items()},
        "verbs": [{"template": f.template, "variants": list(f.variants[1:])} for f in bank.frames],
    }


@pytest.mark.parametrize("bank_path", [BANK, NORMALISER_BANK], ids=["suite bank", "normaliser bank"])
@pytest.mark.parametrize("path, least", FILES, ids=FILE_IDS)
def test_held_out_phrasings_are_sentences_the_training_bank_cannot_make(path, least, bank_path):
    # Measured robustness to wording is only robustness to unseen wording if no sentence of the file is one
    # training (of the model, or of the text normaliser on its extended bank) could sample: check every
    # sentence the bank makes for its action (ParaphraseBank.enumerate with no cap gives all of them; case and
    # final punctuation ignored), and the template match above across all object names.
    import numpy as np

    from conditionnet.text.paraphrases import ParaphraseBank, tidy

    def plain(sentence: str) -> str:
        return tidy(sentence).lower().rstrip(".?!")

    texts = load_texts(
        path,
        [a["text"] for a in yaml.safe_load((BANK.parent.parent / "bartending.yaml").read_text())["actions"]],
    )
    assert len(texts) == 6 and all(len(v) >= least for v in texts.values())
    loaded = ParaphraseBank.load(bank_path)
    bank = as_dict(loaded)
    made = []
    for action, sentences in texts.items():
        generated = {plain(s) for s in loaded.enumerate(action, 10**7, np.random.default_rng(0))}
        assert "pick up the rag" in generated or action != "pick up cloth"  # the enumeration is the full bank
        made += [s for s in sentences if plain(s) in generated or bank_can_generate(s, bank)]
    assert made == []


def test_holdout_phrasings_command_writes_wordings_the_training_half_cannot_make(tmp_path, capsys):
    from conditionnet.cli import main

    out = tmp_path / "split"
    assert main(["data", "holdout-phrasings", "--suite", "bartending", "--holdout", "0.25", "--out", str(out)]) == 0
    assert "24 sentences" in capsys.readouterr().out
    train = yaml.safe_load((out / "train_bank.yaml").read_text())
    heldout = yaml.safe_load((out / "heldout_bank.yaml").read_text())
    texts = load_texts(out / "heldout_texts.yaml")
    assert len(texts) == 6 and all(len(v) == 4 for v in texts.values())
    assert [s for v in texts.values() for s in v if bank_can_generate(s, train)] == []
    assert bank_can_generate("grab the towel", yaml.safe_load(BANK.read_text()))
    # the halves share only the canonical wordings
    for t, h in zip(train["verbs"], heldout["verbs"]):
        assert not set(t["variants"]) & set(h["variants"])
    assert main(["data", "holdout-phrasings", "--suite", "bartending", "--holdout", "1.5", "--out", str(out)]) == 2


def test_development_phrasings_share_no_sentence_with_the_reported_files():
    # settings are chosen on the development file; a sentence in both would be tuned on and then reported
    from conditionnet.text.paraphrases import tidy

    def sentences(path):
        return {tidy(s).lower().rstrip(".?!") for v in yaml.safe_load(path.read_text()).values() for s in v}

    dev = sentences(DEV) | sentences(DEV_MOTION)
    assert len(dev) >= 42 + 48
    reported = sentences(HELDOUT) | sentences(BANK_HOLDOUT) | sentences(FRESH) | sentences(BLIND2) | sentences(BLIND3)
    assert dev.isdisjoint(reported)
