"""Tiny randomly initialised CLIP and ViLT directories (transformers format) for the baseline tests.

No test here: the builders are shared by test_baselines.py and test_experiments.py.
"""

from __future__ import annotations

import json
from pathlib import Path

WORDS = (
    "pick up bottle place on table wipe the lift grab put cup pour juice into cloth is robot holding "
    "there in clean a picture standing upright of"
).split()


def make_tiny_clip(root: Path) -> Path:
    from transformers import CLIPConfig, CLIPImageProcessor, CLIPModel, CLIPTokenizerFast

    root.mkdir(parents=True, exist_ok=True)
    # A byte-level BPE vocabulary that keeps each of WORDS whole: characters, then merges up to the word.
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in sorted(set("".join(WORDS))):
        vocab.setdefault(c, len(vocab))
        vocab.setdefault(c + "</w>", len(vocab))
    merges = []
    for w in WORDS:
        toks = list(w[:-1]) + [w[-1] + "</w>"]
        while len(toks) > 1:
            merges.append((toks[0], toks[1]))
            toks = [toks[0] + toks[1]] + toks[2:]
            vocab.setdefault(toks[0], len(vocab))
    tok = CLIPTokenizerFast(vocab=vocab, merges=list(dict.fromkeys(merges)))
    cfg = CLIPConfig(
        text_config=dict(
            vocab_size=len(vocab),
            hidden_size=32,
            intermediate_size=64,
            num_hidden_layers=1,
            num_attention_heads=2,
            max_position_embeddings=24,
            bos_token_id=0,
            eos_token_id=1,
            pad_token_id=1,
        ),
        vision_config=dict(
            hidden_size=32,
            intermediate_size=64,
            num_hidden_layers=1,
            num_attention_heads=2,
            image_size=32,
            patch_size=8,
        ),
        projection_dim=16,
    )
    CLIPModel(cfg).save_pretrained(root)
    tok.save_pretrained(root)
    CLIPImageProcessor(size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32}).save_pretrained(root)
    return root


def make_tiny_vilt(root: Path) -> Path:
    from transformers import BertTokenizerFast, ViltConfig, ViltForQuestionAnswering, ViltImageProcessor, ViltProcessor

    root.mkdir(parents=True, exist_ok=True)
    vocab = {w: i for i, w in enumerate(["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", "?", *WORDS])}
    tok = BertTokenizerFast(vocab=vocab)
    ViltProcessor(
        image_processor=ViltImageProcessor(size={"shortest_edge": 32}, size_divisor=32), tokenizer=tok
    ).save_pretrained(root)
    cfg = ViltConfig(
        vocab_size=len(vocab),
        hidden_size=32,
        num_hidden_layers=1,
        num_attention_heads=2,
        intermediate_size=64,
        image_size=32,
        patch_size=8,
        max_image_length=-1,
        id2label={0: "yes", 1: "no", 2: "two"},
        label2id={"yes": 0, "no": 1, "two": 2},
    )
    ViltForQuestionAnswering(cfg).save_pretrained(root)
    (root / "README.txt").write_text(json.dumps({"tiny": True}))
    return root
