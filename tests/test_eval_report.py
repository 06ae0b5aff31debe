"""`evaluate_run` end to end on a tiny trained run, and the weighted metrics."""

import json

import pytest
import torch

from conditionnet.evaluation.metrics import classification_metrics
from conditionnet.runs.config import load_config
from conditionnet.testing import TINY_MODEL, write_toy_dataset
from conditionnet.training.loop import train

torch.set_num_threads(1)

TINY = [
    *TINY_MODEL,
    "optim.lr=3e-3",
    "optim.weight_decay=0.01",
    "progress=false",
    "num_threads=1",
    "optim.epochs=15",
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    data = write_toy_dataset(root / "toy", episodes=12)
    run = root / "run"
    train(load_config(None, TINY + [f"data.relations={data / 'toy_suite.yaml'}"]), data, run)
    return data, run


def test_weighted_metrics_match_hand_computation():
    y_true = [0, 0, 0, 1, 1, 2]
    y_pred = [0, 0, 1, 1, 1, 0]
    m = classification_metrics(y_true, y_pred, ["a", "b", "c"])
    assert m["accuracy"] == pytest.approx(4 / 6)
    # per class: a P=2/3 R=2/3; b P=2/3 R=1; c P=0 R=0 ; weights 3,2,1
    assert m["precision"] == pytest.approx((3 * 2 / 3 + 2 * 2 / 3 + 0) / 6)
    assert m["recall"] == pytest.approx((3 * 2 / 3 + 2 * 1 + 0) / 6)
    f_a, f_b = 2 / 3, 2 * (2 / 3) / (2 / 3 + 1)
    assert m["f1"] == pytest.approx((3 * f_a + 2 * f_b) / 6)
    assert m["confusion_matrix"] == [[2, 1, 0], [0, 2, 0], [1, 0, 0]]
    assert m["per_class"]["c"]["support"] == 1


def test_evaluate_writes_metrics_tables_and_figures(trained):
    from conditionnet.evaluation import evaluate_run

    data, run = trained
    m = evaluate_run(run, data, progress=False, timelines=2)
    out = run / "eval"
    saved = json.loads((out / "metrics.json").read_text())
    for task in ("anomaly_detection", "condition_learning"):
        for k in ("accuracy", "precision", "recall", "f1", "per_class", "confusion_matrix"):
            assert k in saved[task]
    assert saved["averaging"] == "weighted" and saved["text"] == "canonical"
    # synthetic features are separable: the tiny model gets the toy right
    assert m["condition_learning"]["f1"] > 0.9 and m["anomaly_detection"]["f1"] > 0.9
    n_val = len(json.loads((run / "split.json").read_text())["val"])
    assert sum(map(sum, saved["anomaly_detection"]["confusion_matrix"])) >= n_val * 2  # >= 1 segment x 2 cameras
    for name in ("report.md", "confusion_condition.png", "confusion_anomaly.png", "predictions.csv", "segments.csv"):
        assert (out / name).exists() and (out / name).stat().st_size > 0
    pngs = list((out / "timelines").glob("*.png"))
    assert 1 <= len(pngs) <= 2
    assert "| anomaly detection |" in (out / "report.md").read_text()


def test_cli_evaluate_and_info(trained, capsys):
    from conditionnet.cli import main

    data, run = trained
    bank = data / "toy_paraphrases.yaml"
    assert (
        main(
            [
                "evaluate",
                "--run",
                str(run),
                "--data",
                str(data),
                "--text",
                "paraphrased",
                "--paraphrase-bank",
                str(bank),
            ]
        )
        == 0
    )
    saved = json.loads((run / "eval-paraphrased" / "metrics.json").read_text())
    assert saved["text"] == "paraphrased" and saved["paraphrase_bank"] == str(bank)
    import csv

    with open(run / "eval-paraphrased" / "segments.csv", newline="") as fh:
        texts = {r["text"] for r in csv.DictReader(fh)}
    assert texts - {"lift block", "lower block"}  # paraphrases were used
    assert main(["info", str(run)]) == 0
    text = capsys.readouterr().out
    assert "trainable" in text and "per timestep" in text and "text encoder: hash" in text
    assert main(["evaluate", "--run", str(data / "nope")]) == 2


def test_texts_file_scores_each_sentence_beside_the_canonical_row(trained, tmp_path):
    import csv

    from conditionnet.datasets import CONDITION_CLASSES, Dataset
    from conditionnet.evaluation import evaluate_run

    data, run = trained
    action = Dataset(data).meta(Dataset(data).episode_ids[0]).segments[0].action
    texts = tmp_path / "texts.yaml"
    texts.write_text(f"{action}:\n  - do it another way\n  - a second wording\n")
    out = tmp_path / "eval"
    m = evaluate_run(run, data, out_dir=out, progress=False, timelines=0, texts_file=texts)
    rows = m["texts"]["rows"]
    assert [r["kind"] for r in rows] == ["canonical", "phrasing", "phrasing", "pooled"]
    assert [r["sentence"] for r in rows[1:3]] == ["do it another way", "a second wording"]
    assert rows[3]["frames"] == rows[1]["frames"] + rows[2]["frames"] == 2 * rows[0]["frames"]
    # the canonical row is the main evaluation restricted to this action's frames
    with open(out / "predictions.csv") as fh:
        mine = [r for r in csv.DictReader(fh) if r["action"] == action]
    expect = classification_metrics(
        [int(r["label"]) for r in mine], [int(r["predicted"]) for r in mine], CONDITION_CLASSES
    )
    assert rows[0]["condition_f1"] == pytest.approx(expect["f1"]) and rows[0]["frames"] == len(mine)
    assert "do it another way" in (out / "texts.md").read_text() and "## Phrasings" in (out / "report.md").read_text()
    summary = m["texts"]["summary"]
    deltas = [r["condition_f1"] - rows[0]["condition_f1"] for r in rows[1:3]]
    assert summary["phrasings"] == 2 and summary["within"] == sum(d >= -0.02 for d in deltas)
    assert summary["mean_delta"] == pytest.approx(sum(deltas) / 2)
    assert summary["worst"]["delta"] == pytest.approx(min(deltas))
    assert (out / "texts.md").read_text().startswith(f"{summary['within']}/2 phrasings within 0.02")


def test_texts_summary_counts_phrasings_within_the_tolerance_and_names_the_worst():
    from conditionnet.evaluation.texts import summary_line, texts_summary

    def row(action, sentence, kind, f1):
        return {"action": action, "sentence": sentence, "kind": kind, "condition_f1": f1}

    rows = [
        row("a", "a", "canonical", 0.90),
        row("a", "a one", "phrasing", 0.89),
        row("a", "a two", "phrasing", 0.50),
        row("a", "(all 2 phrasings)", "pooled", 0.70),
        row("b", "b", "canonical", 0.80),
        row("b", "b one", "phrasing", 0.95),
        row("b", "b none", "phrasing", float("nan")),
    ]
    s = texts_summary(rows)
    assert (s["phrasings"], s["within"]) == (3, 2)
    assert s["mean_delta"] == pytest.approx((-0.01 - 0.40 + 0.15) / 3)
    assert s["worst"] == {"action": "a", "sentence": "a two", "delta": pytest.approx(-0.40)}
    assert summary_line(s).startswith("2/3 phrasings within 0.02") and '"a two"' in summary_line(s)
    assert texts_summary(rows, tolerance=0.5)["within"] == 3
    assert texts_summary(rows[:1])["phrasings"] == 0


def test_texts_file_errors_name_the_file_and_the_key(trained, tmp_path):
    from conditionnet.evaluation import evaluate_run
    from conditionnet.evaluation.texts import TextsFileError

    data, run = trained
    bad = tmp_path / "bad.yaml"
    bad.write_text("juggle the plates:\n  - toss them\n")
    with pytest.raises(TextsFileError, match=r"bad.yaml: key 'juggle the plates' is not an action of the data"):
        evaluate_run(run, data, out_dir=tmp_path / "e", progress=False, texts_file=bad)
    bad.write_text("- just a list\n")
    with pytest.raises(TextsFileError, match="expected a mapping"):
        evaluate_run(run, data, out_dir=tmp_path / "e", progress=False, texts_file=bad)
    assert not (tmp_path / "e" / "metrics.json").exists()


def test_sentences_share_one_state_pass_and_match_one_call_per_sentence():
    import torch

    from conditionnet.datasets import Segment
    from conditionnet.evaluation.report import segment_probabilities, sentence_probabilities

    class Predictor:
        states = 0

        def encode_state(self, tokens):
            self.states += 1
            return None, tokens

        def embed_actions(self, texts):
            return torch.tensor([[float(len(t)), float(t.count("o"))] for t in texts])

        def condition(self, state, emb):
            logits = torch.stack([state[1][:, 0] * emb[:, 0, 0], state[1][:, 1] + emb[:, 0, 1], emb[:, 0, 0] * 0], 1)
            return logits.softmax(-1).unsqueeze(1)

    class Source:
        def tokens(self, eid, cam, f):
            return torch.tensor([f / 10.0, 1.0 - f / 20.0])

    segs = [(0, Segment("a", (0, 4), (4, 8), (8, 12))), (2, Segment("a", (10, 14), (14, 16), (16, 20)))]
    sentences = ["lift it", "raise the block up", "go"]
    model = Predictor()
    together = sentence_probabilities(model, Source(), "e", "front", segs, sentences, batch_size=8)
    frames = {f for _, seg in segs for f in seg.frame_labels()}
    assert model.states == -(-len(frames) // 8) == 2  # one pass per chunk of frames, whatever the sentences
    for sentence, probs in zip(sentences, together):
        texts = {("e", i, "front"): sentence for i, _ in segs}
        alone = segment_probabilities(Predictor(), Source(), "e", "front", segs, texts, batch_size=8)
        assert probs.keys() == alone.keys()
        assert all(torch.allclose(probs[k], alone[k]) for k in alone)
    assert not torch.allclose(together[0][(0, 0)], together[1][(0, 0)])  # the sentences do differ
