"""`conditionnet review`: recorded episodes through LiveMonitor, on toy recordings and imported fixtures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conditionnet.cli import main
from conditionnet.datasets import Dataset
from conditionnet.datasets.format import EFFECT
from conditionnet.evaluation.metrics import classification_metrics
from conditionnet.importers import import_dataset
from conditionnet.monitor.live import UNCERTAIN
from conditionnet.monitor.review import VERDICTS, review_dataset, write_review
from conditionnet.testing import TINY_MODEL, write_toy_dataset
from fixtures_import import make_failure, make_folder, make_lerobot_v21
from fixtures_models import BlockModel


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("review") / "toy", episodes=4, cameras=("front",), seed=1)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    import torch

    from conditionnet.runs.config import load_config
    from conditionnet.training.loop import train

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("review_run")
    data = write_toy_dataset(root / "toy", episodes=4)
    train(load_config(None, [*TINY_MODEL, "progress=false", "num_threads=1", "optim.epochs=1"]), data, root / "run")
    return root / "run"


@pytest.fixture
def patch_encoder(monkeypatch):
    from conditionnet.prediction import Predictor
    from conditionnet.testing import PatchColorEncoder

    monkeypatch.setattr(Predictor, "image_encoder", property(lambda self: PatchColorEncoder(32, grid=4)))


def test_review_agrees_with_the_labels_and_flags_the_failed_grasp(toy, tmp_path):
    ds = Dataset(toy)
    review = review_dataset(ds, BlockModel(), run_name="block", progress=False)
    segs = review.segments
    labelled = [(s.episode, s.action, s.label) for s in segs]
    assert [(s.episode, s.action, s.verdict) for s in segs] == labelled  # the scene is read right: all agree
    failed = [s for s in segs if s.verdict == "effect failed"]
    assert failed and all(s.action == "lift block" for s in failed)
    for s in failed:  # the alarm is raised inside the post phase, on the window-th mismatching frame
        assert s.post[0] <= s.alarm_frame < s.post[1] and s.alarm_frame == s.post[0] + min(8, s.post[1] - s.post[0]) - 1
        assert s.confidence == pytest.approx(0.95, abs=1e-3)
    files = write_review(review, tmp_path / "out", score=classification_metrics)
    data = json.loads((tmp_path / "out" / "review.json").read_text())
    agreement = data["agreement"]
    assert agreement["anomaly"]["accuracy"] == agreement["verdict"]["accuracy"] == 1.0
    # frame level: a missed grasp's aftermath is labelled `unsatisfied`, the scene looks like the pre-state
    assert 0.5 < agreement["condition"]["accuracy"] < 1.0 and agreement["condition"]["support"] > 0
    assert data["counts"]["effect failed"] == len(failed) and len(data["flagged"]) == len(failed)
    assert all((tmp_path / "out" / "timelines" / f"{e}.png").stat().st_size > 0 for e in ds.episode_ids)
    md = (tmp_path / "out" / "review.md").read_text()
    assert "## Flagged segments, most confident first" in md and files["markdown"].endswith("review.md")


def test_review_with_a_model_that_misreads_everything_disagrees(toy, tmp_path):
    class Always:
        def predict(self, images, actions):
            out = np.full((len(images), len(actions), 3), 0.1, np.float32)
            out[..., EFFECT] = 0.8  # "done" everywhere: every pre phase mismatches
            return out

    review = review_dataset(Dataset(toy), Always(), progress=False)
    assert {s.verdict for s in review.segments} == {"precondition violated"}
    assert all(s.alarm_frame == s.pre[0] + min(8, s.pre[1] - s.pre[0]) - 1 for s in review.segments)
    write_review(review, tmp_path, score=classification_metrics, timelines=False)
    agreement = json.loads((tmp_path / "review.json").read_text())["agreement"]
    assert agreement["agreeing"] == 0 and agreement["verdict"]["accuracy"] == 0.0


def _check_outputs(out, ds: Dataset, labels: bool = True) -> dict:
    data = json.loads((out / "review.json").read_text())
    assert [e["episode"] for e in data["episodes"]] == ds.episode_ids
    rows = [s for e in data["episodes"] for s in e["segments"]]
    assert len(rows) == sum(len(ds.meta(e).segments) for e in ds.episode_ids)
    assert all(s["verdict"] in (*VERDICTS, UNCERTAIN) for s in rows)
    # an uncertain segment raised no alarm and names the checked phases nothing confirmed
    assert all(s["alarm_frame"] is None and s["unverified"] for s in rows if s["verdict"] == UNCERTAIN)
    assert data["counts"][UNCERTAIN] == len(data["uncertain"]) == sum(s["verdict"] == UNCERTAIN for s in rows)
    assert data["counts"]["frames_uncertain"] == sum(s["uncertain"] for s in rows) <= data["counts"]["frames_checked"]
    assert all(s["alarm_frame"] is None or s["pre"][0] <= s["alarm_frame"] < s["post"][1] for s in rows)
    confidences = [s["confidence"] for s in data["flagged"]]
    assert confidences == sorted(confidences, reverse=True)
    assert (data["agreement"] is not None) == labels
    assert all((out / "timelines" / f"{e}.png").exists() for e in ds.episode_ids)
    assert "# Review" in (out / "review.md").read_text()
    return data


def test_cli_review_on_an_imported_folder_dataset(tiny_run, patch_encoder, tmp_path, capsys):
    data = tmp_path / "mine"
    import_dataset("folder", make_folder(tmp_path / "src"), data, size=64, video="png")
    out = tmp_path / "review"
    args = ["review", "--run", str(tiny_run), "--data", str(data), "--out", str(out), "--threads", "1"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "reviewed 2 episode(s), 3 segment(s)" in printed
    result = _check_outputs(out, Dataset(data))
    assert [s["label"] for e in result["episodes"] for s in e["segments"]] == ["nominal", "effect failed", "nominal"]
    assert main(args[:-2] + ["--episodes", "ep_x"]) == 2
    assert "ep_x not in" in capsys.readouterr().err


def test_cli_review_on_imported_fino_net_failure_data(tiny_run, patch_encoder, tmp_path, capsys):
    data = tmp_path / "failure"
    import_dataset("failure", make_failure(tmp_path / "FAILURE"), data, size=64, video="png")
    out = tmp_path / "review"
    assert main(["review", "--run", str(tiny_run), "--data", str(data), "--out", str(out), "--camera", "rgb"]) == 0
    result = _check_outputs(out, Dataset(data))
    assert result["counts"]["segments"] == 3 and result["camera"] == "rgb"
    assert main(["review", "--run", str(tiny_run), "--data", str(data), "--out", str(out), "--camera", "top"]) == 2


def test_review_on_an_imported_lerobot_fixture_without_labels(tiny_run, tmp_path):
    from conditionnet.prediction import Predictor
    from conditionnet.testing import HashTextEncoder, PatchColorEncoder

    data = tmp_path / "so100"
    import_dataset("lerobot", make_lerobot_v21(tmp_path / "src"), data, size=64, video="png")
    ds = Dataset(data)
    pred = Predictor.from_run(tiny_run, HashTextEncoder(32), PatchColorEncoder(32, grid=4), amp="fp32")
    review = review_dataset(ds, pred, labels=False, progress=False)
    write_review(review, tmp_path / "out", score=classification_metrics)
    result = _check_outputs(tmp_path / "out", ds, labels=False)
    assert all(s["label"] is None and s["agrees"] is None for e in result["episodes"] for s in e["segments"])
    assert "Labels not used" in (tmp_path / "out" / "review.md").read_text()
