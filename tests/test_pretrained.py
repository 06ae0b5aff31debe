"""Shipped models: `pretrained:NAME` everywhere a run is taken, the card, the stale-simulator guard, evaluation
of fresh data, and a regression check of the shipped bartending weights on stored frames."""

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import conditionnet.pretrained as pretrained
import conditionnet.sim as sim
from conditionnet.cli import main
from conditionnet.evaluation.report import episodes_to_score, evaluate_run
from conditionnet.pretrained import PretrainedError, resolve_run, simulator_mismatch
from conditionnet.runs import load_run
from conditionnet.runs.config import load_config
from conditionnet.testing import TINY_MODEL, write_toy_dataset
from conditionnet.training.loop import train

torch.set_num_threads(1)
REFERENCE = Path(__file__).parent / "data" / "pretrained_bartending_reference.npz"
SHIPPED = Path(pretrained.__file__).parent / "bartending"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny trained run copied into a stand-in package folder as shipped model `tiny`, and its data."""
    root = tmp_path_factory.mktemp("shipped")
    data = write_toy_dataset(root / "toy", episodes=6)
    cfg = load_config(
        None,
        [
            *TINY_MODEL,
            "progress=false",
            "num_threads=1",
            "optim.epochs=1",
        ],
    )
    train(cfg, data, root / "run")
    package = root / "package"
    (package / "tiny").mkdir(parents=True)
    for name in ("config.yaml", "model.safetensors"):
        shutil.copy2(root / "run" / name, package / "tiny" / name)
    (package / "tiny" / "README.md").write_text("# pretrained:tiny\n\nA model card.\n")
    metrics = {"trained_on": {"simulator_version": sim.SIMULATOR_VERSION, "renderer": "tiny"}}
    (package / "tiny" / "metrics.json").write_text(json.dumps(metrics))
    return SimpleNamespace(package=package, data=data, run=root / "run")


@pytest.fixture
def shipped_tiny(tiny, monkeypatch):
    monkeypatch.setattr(pretrained, "_root", lambda: tiny.package)
    return tiny


def test_pretrained_name_resolves_to_the_package_folder_and_paths_pass_through(shipped_tiny, tmp_path):
    assert resolve_run("pretrained:tiny") == shipped_tiny.package / "tiny"
    assert resolve_run(tmp_path) == tmp_path
    assert load_run("pretrained:tiny").run_dir == shipped_tiny.package / "tiny"
    with pytest.raises(PretrainedError, match=r"pretrained:nope.*available: pretrained:tiny"):
        resolve_run("pretrained:nope")


def test_every_run_command_accepts_a_pretrained_name_and_rejects_an_unknown_one(shipped_tiny, capsys):
    for argv in (
        ["evaluate"],
        ["predict", "--image", "x.png", "--action", "pick up bottle"],
        ["monitor", "--scenario", "nominal"],
    ):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--run", "pretrained:nope"])
        assert exc.value.code == 2
        assert "no such shipped model" in capsys.readouterr().err


def test_evaluating_a_shipped_model_scores_all_fresh_episodes_and_writes_beside_the_data(shipped_tiny):
    metrics = evaluate_run("pretrained:tiny", shipped_tiny.data, progress=False, timelines=0)
    assert metrics["split"] == "all" and metrics["episodes"] == 6
    assert (shipped_tiny.data / "eval-pretrained-tiny" / "metrics.json").exists()
    assert not (shipped_tiny.package / "tiny" / "eval").exists()  # the package folder is never written


def test_a_run_scores_its_validation_split_or_all_of_data_it_never_saw():
    split = {"train": ["a", "b"], "val": ["c"]}
    own = SimpleNamespace(episode_ids=["a", "b", "c"], root=Path("own"))
    fresh = SimpleNamespace(episode_ids=["x", "y", "z"], root=Path("fresh"), split=lambda: {"val": ["z"]})
    assert episodes_to_score(split, own, None, Path("run")) == (["c"], "val")
    assert episodes_to_score(split, own, "train", Path("run")) == (["a", "b"], "train")
    assert episodes_to_score(split, fresh, None, Path("run")) == (["x", "y", "z"], "all")
    assert episodes_to_score(None, fresh, None, Path("run")) == (["x", "y", "z"], "all")
    assert episodes_to_score(split, fresh, "val", Path("run")) == (["z"], "dataset val")  # its own split.json
    assert episodes_to_score(split, own, "all", Path("run")) == (["a", "b", "c"], "all")


def test_info_prints_the_card_and_warns_when_the_simulator_changed(shipped_tiny, capsys, monkeypatch):
    assert main(["info", "pretrained:tiny"]) == 0
    out = capsys.readouterr()
    assert "A model card." in out.out and "warning" not in out.err
    assert simulator_mismatch("pretrained:tiny", sim.SIMULATOR_VERSION) is None

    monkeypatch.setattr(sim.config, "SIMULATOR_VERSION", "999")
    assert main(["info", "pretrained:tiny"]) == 0
    assert "installed simulator is version 999" in capsys.readouterr().err
    # the monitor warns before it starts (here it then stops on a bad option, so nothing runs)
    assert main(["monitor", "--run", "pretrained:tiny", "--scenario", "nominal", "--window", "0", "--out", "x"]) == 2
    assert "installed simulator is version 999" in capsys.readouterr().err


# -- the shipped bartending model ---------------------------------------------------------------------


def test_shipped_bartending_model_is_complete_and_matches_the_installed_simulator():
    assert "bartending" in pretrained.available()
    weights = SHIPPED / "model.safetensors"
    assert weights.stat().st_size <= 20 * 2**20
    from safetensors import safe_open

    with safe_open(str(weights), "pt") as f:
        assert {f.get_tensor(k).dtype for k in f.keys()} == {torch.bfloat16}
    metrics = json.loads((SHIPPED / "metrics.json").read_text())
    trained_on = metrics["trained_on"]
    # a deliberate simulator change bumps SIMULATOR_VERSION: then this fails until the model is re-shipped
    assert trained_on["simulator_version"] == sim.SIMULATOR_VERSION, "re-ship: make pretrained (docs/pretrained.md)"
    run = load_run("pretrained:bartending")
    assert run.config.features.image_size == trained_on["image_size"]
    card = (SHIPPED / "README.md").read_text()
    for needed in ("simulator version", "Limits", "make pretrained", f"{trained_on['image_size']} px"):
        assert needed in card


def test_shipped_bartending_model_reproduces_its_predictions_on_stored_frames():
    """Fails when the weights, the preprocessing, the backbone or the text encoder change."""
    from conditionnet.prediction import Predictor

    ref = np.load(REFERENCE)
    predictor = Predictor.from_run("pretrained:bartending", amp="fp32", backbone_runtime="torch")
    probs = np.stack([predictor.predict(f, [str(a)])[0, 0] for f, a in zip(ref["frames"], ref["actions"])])
    np.testing.assert_allclose(probs, ref["probabilities"], atol=0.01)
    assert (probs.argmax(-1) == ref["labels"]).all()  # the stored frames are ones it gets right


@pytest.mark.slow  # ≈ 5 min: 40 fresh episodes simulated, encoded and scored
def test_shipped_bartending_model_scores_fresh_episodes(tmp_path):
    data = tmp_path / "fresh"
    argv = ["sim", "generate", "--episodes", "40", "--seed", "11", "--workers", "2", "--out", str(data)]
    assert main([*argv, "--no-preview", "--no-progress"]) == 0
    size = load_run("pretrained:bartending").config.features.image_size
    assert main(["features", str(data), "--image-size", str(size), "--no-progress"]) == 0
    metrics = evaluate_run("pretrained:bartending", data, out_dir=tmp_path / "eval", progress=False, timelines=0)
    assert metrics["anomaly_detection"]["f1"] >= 0.90
    assert metrics["condition_learning"]["f1"] >= 0.90


def test_evaluation_names_the_command_when_the_features_were_made_differently(tiny):
    from conditionnet.datasets import Dataset
    from conditionnet.features.loading import FeatureSettingsError, open_token_source

    index = tiny.data / "features" / "0123456789abcdef" / "index.json"
    index.parent.mkdir(parents=True)
    index.write_text(json.dumps({"encoder": {"name": "dinov2_vits14", "image_size": 224, "weights_sha256": "ab" * 32}}))
    cfg = load_config(None, ["features.image_size=168", "model.num_patches=144", "progress=false"])
    try:
        with pytest.raises(FeatureSettingsError, match=r"made at 224 px.*needs 168 px.*--image-size 168"):
            open_token_source(cfg, tiny.data, Dataset(tiny.data), strict_settings=True)
    finally:
        shutil.rmtree(index.parent)


def test_ship_writes_bf16_weights_config_metrics_and_a_card_from_the_figures(tiny, tmp_path):
    from conditionnet.scripts.ship import _write_folder

    metrics = {
        "validation": {
            "anomaly_detection": {"accuracy": 0.99, "precision": 0.98, "recall": 0.97, "f1": 0.975, "support": 360},
            "condition_learning": {"accuracy": 0.96, "precision": 0.95, "recall": 0.94, "f1": 0.955, "support": 9000},
            "episodes": 180,
            "split": "val",
        },
        "scenarios": {
            "scenes": [100, 101],
            "passed": 11,
            "runs": 12,
            "false_alarms": 1,
            "failed": [{"scenario": "push_spill", "seed": 101, "task_result": "finished"}],
        },
        "trained_on": {
            "suite": "bartending",
            "simulator_version": "1",
            "dataset_seed": 0,
            "episodes": 604,
            "renderer": "tiny",
            "image_size": 168,
            "text_encoder": "minilm",
            "training_steps": 1624,
            "training_seconds": 3600,
            "training_precision": {"precision": "fp32"},
            "training_cpu": {"model": "Test CPU", "torch_capability": "AVX2"},
            "threads": 2,
            "trainable_parameters": 1234,
            "commit": "abc1234",
        },
        "commands": ["conditionnet train --data D --out R"],
    }
    dest = tmp_path / "pkg" / "tiny"
    _write_folder(dest, tiny.run, load_run(tiny.run), metrics, "tiny")
    _write_folder(dest, tiny.run, load_run(tiny.run), metrics, "tiny")  # re-shipping replaces it whole
    assert sorted(p.name for p in dest.parent.iterdir()) == ["tiny"]
    from safetensors.torch import load_file

    assert {t.dtype for t in load_file(str(dest / "model.safetensors")).values()} == {torch.bfloat16}
    card = (dest / "README.md").read_text()
    for figure in (
        "**0.975**",
        "**0.955**",
        "**11/12**",
        "push_spill (scene 101: finished)",
        "version **1**",
        "168 px",
        "1 false alarm in all",
        "on 2 threads of Test CPU, torch capability AVX2 (fp32)",
    ):
        assert figure in card
    assert "conditionnet train --data D --out R" in card
    assert "`minilm` (frozen)" in card
    assert json.loads((dest / "metrics.json").read_text()) == metrics

    from conditionnet.scripts.ship import model_card

    metrics["trained_on"]["text_adapter"] = {"settings": {"lora_rank": 8, "steps": 200}, "bank": {"name": "b.yaml"}}
    row = next(line for line in model_card("tiny", metrics).splitlines() if line.startswith("| text encoder"))
    assert "LoRA adapter in `text_adapter/` (rank 8, 200 steps" in row and "`b.yaml`" in row
    assert "(frozen)" not in row  # adapted, so not the installed encoder as it is

    metrics["trained_on"]["text_normaliser"] = {"settings": {"lora_rank": 8, "steps": 200}, "bank": {"name": "b"}}
    card = model_card("tiny", metrics)
    row = next(line for line in card.splitlines() if line.startswith("| text encoder"))
    assert "text normaliser in `text_normaliser/` (a LoRA adapter of rank 8, 200 steps" in row
    assert "reads any sentence as one of them" in card


def test_the_card_names_the_palette_of_its_training_data():
    from conditionnet.scripts.ship import _palette_note

    assert _palette_note({}) == "the training palette"  # metrics from before the palette was recorded
    mixed = _palette_note({"palette": "random", "palette_share": 0.25})
    assert mixed.startswith("25% of the episodes in the `random` palette") and mixed.endswith("the training palette")
    assert _palette_note({"palette": "random", "palette_share": 1.0}) == "every episode in the `random` palette"


def test_ship_refuses_a_text_normaliser_made_for_another_encoder(tiny, tmp_path, capsys):
    from conditionnet.cli import main

    (tmp_path / "norm").mkdir()
    (tmp_path / "norm" / "adaptation.json").write_text('{"settings": {"objective": "contrast"}, "actions": []}')
    argv = [
        "ship",
        "--run",
        str(tiny.run),
        "--dest",
        str(tmp_path / "pkg"),
        "--text-normaliser",
        str(tmp_path / "norm"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--text-normaliser" in err and "objective 'contrast'" in err and not (tmp_path / "pkg").exists()


def test_ship_refuses_a_run_whose_text_encoder_is_a_whole_local_encoder(tiny, tmp_path, capsys):
    import yaml

    from conditionnet.cli import main

    run = tmp_path / "run"
    shutil.copytree(tiny.run, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    (tmp_path / "adapted").mkdir()
    (tmp_path / "adapted" / "model.safetensors").write_text("a whole fine-tuned encoder")
    cfg["features"]["text_path"] = str(tmp_path / "adapted")
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["ship", "--run", str(run), "--dest", str(tmp_path / "pkg")]) == 2
    assert "features.text_path" in capsys.readouterr().err and not (tmp_path / "pkg").exists()


def test_ship_carries_a_text_adapter_and_normaliser_and_the_shipped_config_reads_them_from_the_folder(tiny, tmp_path):
    import yaml

    from conditionnet.scripts.ship import TEXT_ADAPTER, TEXT_NORMALISER, _copy_config

    adapter, normaliser = tmp_path / "adapter", tmp_path / "normaliser"
    for folder in (adapter, normaliser):
        folder.mkdir()
        for name, body in [
            ("adapter_config.json", "{}"),
            ("adapter_model.safetensors", "w"),
            ("adaptation.json", "{}"),
        ]:
            (folder / name).write_text(body)
    (normaliser / "anchors.safetensors").write_text("a")
    run = tmp_path / "run"
    shutil.copytree(tiny.run, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["features"]["text_path"] = str(adapter)
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    dest = tmp_path / "pkg"
    dest.mkdir()
    _copy_config(run, load_run(run), dest, str(normaliser))
    shutil.copy2(run / "model.safetensors", dest / "model.safetensors")
    assert sorted(p.name for p in (dest / TEXT_ADAPTER).iterdir()) == sorted(p.name for p in adapter.iterdir())
    assert sorted(p.name for p in (dest / TEXT_NORMALISER).iterdir()) == sorted(p.name for p in normaliser.iterdir())
    features = yaml.safe_load((dest / "config.yaml").read_text())["features"]
    assert (features["text_path"], features["text_normaliser"]) == (TEXT_ADAPTER, TEXT_NORMALISER)
    assert features["text_snap"] is True  # a package with a normaliser snaps wordings unless told not to
    for normaliser_arg, snap in [(str(normaliser), False), ("", True)]:
        other = tmp_path / f"pkg-{bool(normaliser_arg)}-{snap}"
        other.mkdir()
        _copy_config(run, load_run(run), other, normaliser_arg, snap)
        assert yaml.safe_load((other / "config.yaml").read_text())["features"]["text_snap"] is False
    shutil.rmtree(adapter)  # the shipped copy does not depend on the original folders
    shutil.rmtree(normaliser)
    moved = tmp_path / "conditionnet" / "pretrained" / "tiny"
    shutil.move(dest, moved)
    loaded = load_run(moved).config.features
    assert (loaded.text_path, loaded.text_normaliser) == (str(moved / TEXT_ADAPTER), str(moved / TEXT_NORMALISER))
    tomllib = pytest.importorskip("tomllib")
    patterns = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["conditionnet"]
    package = tmp_path / "conditionnet"
    installed = {p for pattern in patterns for p in package.glob(pattern)}
    assert {p for p in moved.rglob("*") if p.is_file()} <= installed  # every shipped file goes into the wheel


def test_ship_recipe_makes_a_normaliser_adds_views_and_the_text_adapter_only_when_asked_and_resumes(
    tmp_path, monkeypatch
):
    import conditionnet.cli as cli
    from conditionnet.scripts.ship import SHIP_NORMALISER, TEXT_ADAPTER, TEXT_NORMALISER, run_recipe

    calls: list[list[str]] = []
    made = {
        "train": tmp_path / "run" / "model.safetensors",
        "evaluate": tmp_path / "run" / "eval" / "metrics.json",
    }

    def marker(argv):
        if argv[:2] == ["data", "adapt-text"]:
            return Path(argv[argv.index("--out") + 1]) / "adaptation.json"
        return made.get(argv[0])

    def fake_main(argv):  # records each step and leaves the file that marks it finished
        calls.append(argv)
        if (path := marker(argv)) is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("{}")
        return 0

    def steps():
        return [c[1] if c[0] == "data" else c[0] for c in calls]

    monkeypatch.setattr(cli, "main", fake_main)
    run_recipe(tmp_path)  # the shipped model's recipe
    assert steps() == ["sim", "features", "adapt-text", "train", "evaluate"]
    normalise = calls[2][calls[2].index("canonical") + 1 :]
    assert normalise == [*SHIP_NORMALISER, "--out", str(tmp_path / TEXT_NORMALISER)]
    assert not any("augment" in a or "text_path" in a for c in calls for a in c)

    for f in [*made.values(), tmp_path / TEXT_NORMALISER / "adaptation.json"]:
        f.unlink(missing_ok=True)
    calls.clear()
    run_recipe(tmp_path, views=True, text_adapter=True)
    assert steps() == ["sim", "features", "features", "adapt-text", "adapt-text", "train", "evaluate"]
    assert "--augment-views" in calls[2] and "features.augment_views=1" in calls[5]
    assert f"features.text_path={tmp_path / TEXT_ADAPTER}" in calls[5]
    assert "--objective" not in calls[3]  # the adapter the model trains on, then the normaliser

    # a re-run after training stopped part-way: generation and features re-check themselves, the finished
    # adapter and normaliser are kept, training resumes from its checkpoints
    made["train"].unlink()
    made["evaluate"].unlink()
    (tmp_path / "run" / "checkpoints").mkdir()
    calls.clear()
    run_recipe(tmp_path, views=True, text_adapter=True)
    assert steps() == ["sim", "features", "features", "train", "evaluate"]
    assert calls[3][-1] == "--resume"


def test_ship_recipe_draws_a_quarter_of_its_episodes_in_random_colours_unless_told_otherwise(tmp_path):
    from conditionnet.scripts.ship import recipe

    plain, mixed = recipe(tmp_path, palette_share=0), recipe(tmp_path)
    assert not any("--palette" in a for c in plain for a in c)
    assert mixed[0] == [
        *plain[0][:-2],
        "--palette",
        "random",
        "--palette-share",
        "0.25",
        "--out",
        str(tmp_path / "data"),
    ]
    assert mixed[1:] == plain[1:]  # the same features, normaliser, training and evaluation


def test_ship_refuses_a_palette_share_outside_0_1_before_any_work(tmp_path, capsys):
    from conditionnet.cli import main

    assert main(["ship", "--palette-share", "1.5", "--work", str(tmp_path / "work")]) == 2
    assert "--palette-share must be between 0 and 1, got 1.5" in capsys.readouterr().err
    assert not (tmp_path / "work").exists()
