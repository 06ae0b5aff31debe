"""Must-show: a LeRobot-layout dataset (parquet + MP4, written as LeRobot writes it) is imported and its
episodes train for a few steps with `conditionnet train` (real frozen image features, tiny model)."""

import json
from pathlib import Path

from conditionnet.cli import main
from fixtures_import import make_lerobot_v30


def test_imported_lerobot_episodes_train(tmp_path, capsys):
    src = make_lerobot_v30(tmp_path / "src", lengths=(6, 6, 6, 6))  # 16 labelled frames to encode
    data, run = tmp_path / "data", tmp_path / "run"
    assert main(["data", "import", "--format", "lerobot", str(src), "--out", str(data)]) == 0
    assert main(["data", "validate", str(data)]) == 0
    code = main(
        [
            "train",
            "--data",
            str(data),
            "--out",
            str(run),
            "--config",
            str(Path(__file__).resolve().parents[1] / "configs" / "train_default.yaml"),
            "optim.epochs=2",
            "data.batch_size=2",
            "data.val_triplets=4",
            "optim.warmup_epochs=0",
            "model.width=64",
            "model.num_heads=2",
            "model.state_depth=1",
            "model.condition_depth=1",
            "model.head_hidden=32",
            "progress=false",
            "log_every_steps=1",
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert (run / "model.safetensors").exists()
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["finished"] and summary["global_step"] >= 2 and summary["train_units"] > 0
    assert json.loads((data / "import_report.json").read_text())["format"] == "lerobot"
