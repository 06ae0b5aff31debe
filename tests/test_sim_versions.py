"""Each simulator's own version: recorded in the dataset, checked on resume, compared with a model's card;
and the monitor's warning when a run was trained on another suite than the one it monitors."""

import json

import pytest

import conditionnet.sim.config as bartending_config
import conditionnet.sim.tabletop.config as tabletop_config
from conditionnet.datasets import DatasetWriter
from conditionnet.monitor.runner import trained_suite
from conditionnet.scripts.monitor import run_warnings
from conditionnet.sim.generate import GenerateConfig, _writer, check_resumable
from conditionnet.sim.simulators import simulator_version
from conditionnet.suites import load_suite


def test_each_simulator_reads_its_own_version(monkeypatch):
    assert simulator_version("bartending") == bartending_config.SIMULATOR_VERSION
    monkeypatch.setattr(tabletop_config, "SIMULATOR_VERSION", "7")
    assert simulator_version("tabletop") == "7"
    assert simulator_version("bartending") == bartending_config.SIMULATOR_VERSION
    with pytest.raises(ValueError, match="no simulator 'kitchen'"):
        simulator_version("kitchen")


def test_the_generator_records_the_suites_simulator_version(tmp_path, monkeypatch):
    monkeypatch.setattr(tabletop_config, "SIMULATOR_VERSION", "7")
    writer = _writer(GenerateConfig(out=tmp_path / "tt", suite="tabletop"))
    assert json.loads((tmp_path / "tt" / "dataset.json").read_text())["extra"]["simulator_version"] == "7"
    check_resumable(writer)  # the same version resumes


def test_resuming_a_dataset_of_another_simulator_version_is_refused(tmp_path, monkeypatch):
    writer = _writer(GenerateConfig(out=tmp_path / "tt", suite="tabletop"))
    monkeypatch.setattr(tabletop_config, "SIMULATOR_VERSION", "8")
    with pytest.raises(ValueError, match=r"dataset\.json: extra\.simulator_version is 1.*version 8.*new --out"):
        check_resumable(_writer(GenerateConfig(out=tmp_path / "tt", suite="tabletop")))
    assert writer.info.extra["simulator_version"] == "1"  # the header on disk is left as it was


def test_a_header_without_a_version_counts_as_version_1(tmp_path):
    writer = DatasetWriter(tmp_path / "old", suite="bartending", extra={})
    check_resumable(writer)  # bartending is version 1


def test_resuming_with_other_scene_settings_is_refused_naming_the_setting(tmp_path):
    from conditionnet.sim.config import Looks, SceneConfig

    cfg = GenerateConfig(out=tmp_path / "d")
    check_resumable(_writer(cfg), cfg.scene)  # the same settings resume
    header = (tmp_path / "d" / "dataset.json").read_text()
    other = SceneConfig(looks=Looks(palette="random"))
    with pytest.raises(ValueError, match=r"extra\.scene\.looks\.palette: 'train' on disk, 'random' asked.*new --out"):
        check_resumable(_writer(GenerateConfig(out=tmp_path / "d", scene=other)), other)
    with pytest.raises(ValueError, match=r"extra\.scene\.fov_deg: 50\.0 on disk, 60\.0 asked"):
        check_resumable(_writer(cfg), SceneConfig(fov_deg=60.0))
    assert (tmp_path / "d" / "dataset.json").read_text() == header  # the header on disk is left as it was


def test_a_setting_the_header_predates_counts_as_its_default(tmp_path):
    from conditionnet.sim.config import Looks, SceneConfig

    cfg = GenerateConfig(out=tmp_path / "d")
    path = tmp_path / "d" / "dataset.json"
    _writer(cfg)
    info = json.loads(path.read_text())
    del info["extra"]["scene"]["looks"]["palette_share"]  # a dataset written before the field existed
    path.write_text(json.dumps(info))
    check_resumable(_writer(cfg), cfg.scene)
    with pytest.raises(ValueError, match=r"looks\.palette_share: 1\.0 on disk, 0\.5 asked"):
        check_resumable(_writer(cfg), SceneConfig(looks=Looks(palette="random", palette_share=0.5)))


def test_sim_generate_refuses_to_resume_with_other_looks(tmp_path, capsys):
    from conditionnet.cli import main

    argv = ["sim", "generate", "--episodes", "1", "--workers", "1", "--cameras", "front", "--image-size", "64"]
    argv += ["--out", str(tmp_path / "d"), "--no-preview", "--no-progress"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main([*argv, "--episodes", "2", "--light", "0.6"]) == 2
    assert "extra.scene.looks.light: 1.0 on disk, 0.6 asked" in capsys.readouterr().err
    assert len(list((tmp_path / "d" / "episodes").iterdir())) == 1  # nothing added


def _run_trained_on(tmp_path, suite: str):
    data = tmp_path / "data"
    DatasetWriter(data, suite=suite)
    run = tmp_path / "run"
    run.mkdir()
    (run / "train_summary.json").write_text(json.dumps({"data_dir": str(data)}))
    return run


def test_monitor_warns_when_the_run_was_trained_on_another_suite(tmp_path):
    run = _run_trained_on(tmp_path, "tabletop")
    assert trained_suite(run) == "tabletop"
    assert run_warnings(run, load_suite("tabletop")) == []
    (warning,) = run_warnings(run, load_suite("bartending"))
    assert "trained on suite 'tabletop', not on 'bartending'" in warning and "--suite tabletop" in warning


def test_a_run_whose_data_moved_gives_no_suite_warning(tmp_path):
    run = _run_trained_on(tmp_path, "tabletop")
    (tmp_path / "data" / "dataset.json").unlink()
    assert trained_suite(run) is None
    assert run_warnings(run, load_suite("bartending")) == []
