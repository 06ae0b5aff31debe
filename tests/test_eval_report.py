"""`evaluate_run` end to end on a tiny trained run, and the weighted metrics."""

import json

import pytest
import torch

from conditionnet.evaluation.metrics import classification_metrics
from conditionnet.runs.config import load_config
from conditionnet.testing import write_toy_dataset
from conditionnet.training.loop import train

torch.set_num_threads(1)

TINY = [
    "model.width=32",
    "model.num_heads=4",
    "model.token_dim=32",
    "model.text_dim=32",
    "model.head_hidden=32",
    "model.num_patches=16",
    "data.batch_size=8",
    "features.text_encoder=hash",
    "features.source=synthetic",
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
    from conditionnet.text.paraphrases import bundled_bank_path

    bank = bundled_bank_path("bartending")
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
    assert texts - {"pick up bottle", "place bottle on table"}  # paraphrases were used
    assert main(["info", str(run)]) == 0
    text = capsys.readouterr().out
    assert "trainable" in text and "per timestep" in text
    assert main(["evaluate", "--run", str(data / "nope")]) == 2
