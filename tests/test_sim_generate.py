"""Generator: deterministic plans and frames, valid datasets, resumability, full-task overlap, CLI."""

import json

import numpy as np
import pytest

from conditionnet.datasets import Dataset
from conditionnet.datasets.validate import validate_dataset
from conditionnet.sim import TASK, BartendingScene, EpisodeSpec, SceneConfig, failures, run_episode
from conditionnet.sim.generate import PAPER_SUCCESS_RATE, GenerateConfig, generate, plan_episode


def test_plans_are_deterministic_balanced_and_paper_like(tmp_path):
    cfg = GenerateConfig(out=tmp_path, episodes=544, seed=0)
    plans = [plan_episode(cfg, i) for i in range(cfg.episodes)]
    assert plans == [plan_episode(cfg, i) for i in range(cfg.episodes)]
    assert [p.actions[0] for p in plans[:6]] == list(TASK)
    planned_fail = sum(p.failure_index is not None for p in plans) / len(plans)
    assert abs(planned_fail - (1 - PAPER_SUCCESS_RATE)) < 0.05
    other = GenerateConfig(out=tmp_path, episodes=544, seed=1)
    assert [plan_episode(other, i).seed for i in range(10)] != [p.seed for p in plans[:10]]
    kinds = {p.plan.kind for p in plans}
    assert {"spill", "grasp_miss", "pushed", "missing_object", "topple", "dirt_left"} <= kinds


def test_pour_gets_a_larger_share_of_failures_and_the_overall_rate_holds(tmp_path):
    rates = {a: failures.failure_rate(a, 0.25, TASK) for a in TASK}
    assert rates["pour juice into cup"] == pytest.approx(2 * rates["wipe table"])
    assert sum(rates.values()) / len(TASK) == pytest.approx(0.25)
    # saturation: the pour cannot fail more than always; the other actions take the rest
    high = {a: failures.failure_rate(a, 0.9, TASK) for a in TASK}
    assert high["pour juice into cup"] == 1.0 and sum(high.values()) / len(TASK) == pytest.approx(0.9)
    assert all(failures.failure_rate(a, 1.0, TASK) == 1.0 for a in TASK)
    assert all(failures.failure_rate(a, 0.0, TASK) == 0.0 for a in TASK)
    with pytest.raises(ValueError, match="unknown action"):
        failures.failure_rate("juggle", 0.25, TASK)

    plans = [plan_episode(GenerateConfig(out=tmp_path, episodes=544, seed=0), i) for i in range(544)]
    failed = {a: sum(p.failure_index is not None for p in plans if p.actions[0] == a) for a in TASK}
    assert failed["pour juice into cup"] > 1.5 * max(v for a, v in failed.items() if a != "pour juice into cup")
    # juice on the table: enough distinct spilled pours to learn from
    wet = sum(p.plan.kind in ("spill", "pushed") for p in plans if p.actions[0] == "pour juice into cup")
    assert wet >= 20


def test_episode_frames_and_labels_are_deterministic():
    cfg = SceneConfig(image_size=(40, 40))
    plan = failures.plan("pour juice into cup", "spill", np.random.default_rng(3))
    spec = EpisodeSpec("d", 9, ("pour juice into cup",), 0, plan)
    runs = []
    frames = []
    runs.append((frames, run_episode(spec, cfg, on_frame=frames.append)))
    # a worker reuses its scene: an earlier episode must not leak into the next one
    with BartendingScene(cfg) as scene:
        run_episode(EpisodeSpec("e", 1, ("wipe table",)), scene=scene, render=False)
        frames = []
        runs.append((frames, run_episode(spec, scene=scene, on_frame=frames.append)))
    (f1, r1), (f2, r2) = runs
    assert len(f1) == len(f2) == r1.num_frames
    assert all(np.array_equal(a["front"], b["front"]) and np.array_equal(a["side"], b["side"]) for a, b in zip(f1, f2))
    assert r1.segments == r2.segments and r1.info["juice"] == r2.info["juice"]
    other = run_episode(EpisodeSpec("d", 10, ("pour juice into cup",), 0, plan), cfg, render=False)
    assert other.info["layout"] != r1.info["layout"]  # another seed is another world


def test_generate_writes_a_valid_224_two_camera_dataset_and_resumes(tmp_path):
    out = tmp_path / "ds"
    cfg = GenerateConfig(out=out, episodes=2, seed=5, workers=1, progress=False)
    report = generate(cfg)
    assert report.written == 2 and not report.errors
    assert validate_dataset(out) == []
    ds = Dataset(out)
    assert ds.info.cameras == ("front", "side") and tuple(ds.info.image_size) == (224, 224)
    eid = ds.episode_ids[0]
    meta = ds.meta(eid)
    seg = meta.segments[0]
    frames = ds.read_frames(eid, "side", [0, seg.post[1] - 1])
    assert frames[0].shape == (224, 224, 3)
    assert len(meta.extra["frame_phases"]) == meta.num_frames
    assert meta.extra["spec"]["actions"] == [seg.action]
    assert (out / "split.json").exists() and (out / "preview.png").exists()
    before = (out / "episodes" / eid / "episode.json").read_text()
    again = generate(cfg)
    assert again.written == 0 and again.skipped == 2
    assert (out / "episodes" / eid / "episode.json").read_text() == before

    # an episode another simulator version planned differently is not silently kept on resume
    import json

    path = out / "episodes" / eid / "episode.json"
    doc = json.loads(before)
    doc["extra"]["spec"]["params"] = {"approach_ticks": 99}
    path.write_text(json.dumps(doc))
    stale = generate(cfg)
    assert stale.written == 0 and stale.skipped == 1 and len(stale.errors) == 1
    where, message = stale.errors[0]
    assert where == eid and str(path) in message and "params" in message and "new --out" in message


def test_full_task_segments_overlap_and_succeed():
    spec = EpisodeSpec("full", 4, TASK)
    result = run_episode(spec, SceneConfig(image_size=(32, 32)), render=False)
    segs = result.segments
    assert [s.action for s in segs] == list(TASK)
    assert all(s.success and s.precondition_met for s in segs), [(s.action, s.failure) for s in segs]
    for prev, nxt in zip(segs, segs[1:]):
        assert nxt.pre[0] == prev.post[0] and nxt.pre[1] > prev.post[1]  # k's effect overlaps k+1's pre
    assert segs[-1].post[1] == result.num_frames


def test_whole_task_episodes_come_in_both_chain_orders_from_the_initial_world(tmp_path):
    from conditionnet.sim.episode import TASK_ORDERS

    cfg = GenerateConfig(out=tmp_path, episodes=0, task_episodes=30, seed=0)
    plans = [plan_episode(cfg, i, whole_task=True) for i in range(cfg.task_episodes)]
    assert {p.actions for p in plans} == set(TASK_ORDERS) and all(p.stage == 0 for p in plans)
    for p in plans:
        if p.failure_index is not None:  # the failure lands on the action it was drawn for
            assert p.plan.kind in failures.kinds_for(p.actions[p.failure_index])
    cloth_first = TASK_ORDERS[1]
    result = run_episode(EpisodeSpec("c", 4, cloth_first), SceneConfig(image_size=(32, 32)), render=False)
    assert [s.action for s in result.segments] == list(cloth_first)
    assert all(s.success and s.precondition_met for s in result.segments), [
        (s.action, s.failure) for s in result.segments
    ]
    pick = result.segments[0]
    assert result.conditions["pick up bottle"][pick.pre[0]] == "precondition"  # the bottle waits on the table
    assert result.conditions["pick up bottle"][result.segments[3].pre[1] - 1] == "precondition"
    assert result.conditions["wipe table"][result.segments[0].post[1] - 1] == "precondition"  # cloth held, table dirty


def test_whole_task_failures_take_every_kind_in_turn_in_both_orders(tmp_path):
    from conditionnet.sim.episode import TASK_ORDERS
    from conditionnet.sim.generate import config_from_preset

    cfg = config_from_preset("paper", out=tmp_path, episodes=0)
    plans = [plan_episode(cfg, i, whole_task=True) for i in range(cfg.task_episodes)]
    failing = [p for p in plans if p.failure_index is not None]
    fail_p = 2 * (1 - cfg.success_rate)
    assert len(failing) == int(cfg.task_episodes * fail_p)
    shown = {(p.actions[p.failure_index], p.plan.kind) for p in failing}
    assert shown == set(failures.TASK_FAILURES)  # the aftermath of every kind, a missing bottle included
    for pair in failures.TASK_FAILURES[: len(failing) - len(failures.TASK_FAILURES)]:
        orders = {p.actions for p in failing if (p.actions[p.failure_index], p.plan.kind) == pair}
        assert orders == set(TASK_ORDERS), pair  # the second round runs the other chain first
    assert len({p.actions for p in plans if p.failure_index is None}) == 2  # nominal ones in both orders too
    # evenly spread over the indices: a shorter run (`--task-episodes 10`) keeps the rate
    for start in range(0, cfg.task_episodes, 10):
        assert sum(p.failure_index is not None for p in plans[start : start + 10]) in (5, 6)
    none = [plan_episode(GenerateConfig(out=tmp_path, task_episodes=10, success_rate=1.0), i, True) for i in range(10)]
    assert all(p.failure_index is None for p in none)
    every = [plan_episode(GenerateConfig(out=tmp_path, task_episodes=10, success_rate=0.0), i, True) for i in range(10)]
    assert all(p.failure_index is not None for p in every)


def test_full_task_failure_propagates_to_later_preconditions():
    plan = failures.plan("pick up bottle", "grasp_miss", np.random.default_rng(0))
    result = run_episode(EpisodeSpec("f", 6, TASK, 0, plan), SceneConfig(image_size=(32, 32)), render=False)
    first, pour = result.segments[0], result.segments[1]
    assert first.failure == "grasp_miss"
    assert not pour.precondition_met and pour.failure == "missing_object"


def test_cli_task_episodes_and_errors(tmp_path, capsys):
    from conditionnet.cli import main

    out = tmp_path / "task"
    rc = main(
        [
            "sim",
            "generate",
            "--episodes",
            "0",
            "--task-episodes",
            "1",
            "--workers",
            "1",
            "--seed",
            "2",
            "--image-size",
            "48",
            "--out",
            str(out),
            "--no-progress",
            "--no-preview",
        ]
    )
    assert rc == 0
    assert validate_dataset(out) == []
    assert main(["data", "validate", str(out)]) == 0
    paths = list((out / "episodes").glob("*/episode.json"))
    assert [p.parent.name for p in paths] == ["bartending-task-s2-00000"]
    meta = json.loads(paths[0].read_text())
    assert len(meta["segments"]) == 6
    # every task action's measured state at every frame, consistent with the segment labels
    assert sorted(meta["conditions"]) == sorted(TASK)
    assert all(len(v) == meta["num_frames"] for v in meta["conditions"].values())
    for seg in meta["segments"]:
        if seg["success"]:
            end = seg["post"][1] - 1
            assert meta["conditions"][seg["action"]][end] == 1  # its effect holds at the end of its post phase
    assert main(["sim", "generate", "--out", str(tmp_path / "x")]) == 2
    assert "--episodes" in capsys.readouterr().err
    assert main(["sim", "preview", str(out), "--out", str(tmp_path / "sheet.png")]) == 0
    assert (tmp_path / "sheet.png").stat().st_size > 1000


def test_resume_with_other_settings_is_refused(tmp_path, capsys):
    from conditionnet.cli import main

    args = [
        "sim",
        "generate",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "d"),
        "--no-progress",
        "--no-preview",
    ]
    from conditionnet.datasets import DatasetWriter

    DatasetWriter(tmp_path / "d", suite="bartending", image_size=(48, 48))
    assert main(args) == 2  # the existing dataset is 48x48, this run would be 224x224
    assert "image_size" in capsys.readouterr().err


def test_presets(tmp_path):
    from conditionnet.sim.generate import config_from_preset

    paper = config_from_preset("paper", out=tmp_path)
    assert (paper.episodes, paper.task_episodes) == (544, 60)
    only_tasks = config_from_preset("paper", out=tmp_path, episodes=0)
    assert (only_tasks.episodes, only_tasks.task_episodes) == (0, 60)
    assert config_from_preset("quick", out=tmp_path).task_episodes == 0
    with pytest.raises(ValueError, match="at least one episode"):
        config_from_preset(None, out=tmp_path, episodes=0)
    assert config_from_preset("quick", out=tmp_path, episodes=5).episodes == 5
    with pytest.raises(ValueError, match="preset"):
        config_from_preset("huge", out=tmp_path)


@pytest.mark.parametrize("suite", ["bartending", "tabletop"])
def test_default_showcase_covers_each_failure_kind_once(suite):
    from conditionnet.sim.preview import default_showcase
    from conditionnet.sim.simulators import get_simulator

    sim = get_simulator(suite)
    cases = default_showcase(suite)
    assert cases[0] == (sim.task[0], "none")
    kinds = [kind for _, kind in cases[1:]]
    catalogue = sim.failures.CATALOGUE
    assert sorted(kinds) == sorted({k for ks in catalogue.values() for k, _ in ks})
    assert all(kind in dict(catalogue[action]) for action, kind in cases[1:])


def test_showcase_names_an_unknown_suite(tmp_path, capsys):
    from conditionnet.cli import main

    assert main(["sim", "preview", "--showcase", "--suite", "kitchen", "--out", str(tmp_path / "s.png")]) == 2
    assert "kitchen" in capsys.readouterr().err
    assert not (tmp_path / "s.png").exists()


@pytest.mark.slow
def test_showcase_sheet_of_tabletop(tmp_path):
    from conditionnet.sim.preview import showcase

    cases = [("pick up cup", "none"), ("pick up cup", "grasp_miss")]
    path = showcase(tmp_path / "show.png", cases=cases, simulator="tabletop")
    assert path.stat().st_size > 10000


@pytest.mark.slow
def test_showcase_sheet(tmp_path):
    from conditionnet.sim.preview import showcase

    path = showcase(tmp_path / "show.png", cases=[("pour juice into cup", "none"), ("pour juice into cup", "spill")])
    assert path.stat().st_size > 10000


@pytest.mark.slow
def test_quick_preset_runs(tmp_path):
    from conditionnet.sim.generate import config_from_preset

    report = generate(config_from_preset("quick", out=tmp_path / "q", progress=False))
    assert report.written == 36 and not report.errors
    assert validate_dataset(tmp_path / "q") == []


def _spawned_workers(pid: int) -> list[int]:
    """The multiprocessing workers whose parent is `pid` (Linux /proc)."""
    from pathlib import Path

    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_sigterm_stops_the_worker_processes_too(tmp_path):
    import os
    import subprocess
    import sys
    import time

    out = tmp_path / "d"
    cmd = [sys.executable, "-m", "conditionnet.cli", "sim", "generate", "--episodes", "40", "--workers", "2"]
    cmd += ["--seed", "3", "--image-size", "48", "--out", str(out), "--no-progress", "--no-preview"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("episodes/*/episode.json")) and time.monotonic() < deadline:
            assert proc.poll() is None, "generation ended before it could be interrupted"
            time.sleep(0.2)
        workers = _spawned_workers(proc.pid)
        assert len(workers) == 2
        proc.terminate()
        assert proc.wait(timeout=60) == 128 + 15
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 30
    while any(os.path.exists(f"/proc/{w}") for w in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    survivors = [w for w in workers if os.path.exists(f"/proc/{w}")]
    for w in survivors:  # do not leave them writing into tmp_path
        os.kill(w, 9)
    assert not survivors, "workers outlived the terminated run"
