"""The experiment runner: rows x seeds, resumability, not-run rows, tables/plot/latency, paraphrase partition."""

from __future__ import annotations

import json

import pytest

from conditionnet.datasets.synthetic import make_synthetic_dataset
from conditionnet.experiments.config import ExperimentConfigError, default_rows, load_experiment_config
from test_baselines_fixtures import make_tiny_clip, make_tiny_vilt

TINY_TRAIN = [
    "features.source=synthetic",
    "optim.epochs=2",
    "data.batch_size=8",
    "progress=false",
    "amp=fp32",
    "data.val_triplets=0",
    "checkpoint_every_steps=1000",
]
TINY_MODELS = {
    "conditionnet": [
        "model.token_dim=32",
        "model.num_patches=16",
        "model.width=32",
        "model.num_heads=2",
        "model.head_hidden=32",
    ],
    "dino_mlp": ["model.token_dim=32", "model.num_tokens=17", "model.hidden=32"],
}


def tiny_config(**extra):
    data = {
        "seeds": 2,
        "features": "synthetic",
        "text_encoder": "hash",
        "paraphrase_bank": "bartending",
        "train_overrides": TINY_TRAIN,
        "model_overrides": TINY_MODELS,
        "frame": {"epochs": 2, "hidden": 32},
        "fino": {"image_size": 40, "filters": [4, 8, 8], "head_hidden": 16, "epochs": 1, "batch_size": 4},
        "latency": {"tiny": True, "runs": 2, "warmup": 1},
        "eval_timelines": 0,
    }
    data.update(extra)
    return load_experiment_config(None, data)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    # Bartending actions: the rows paraphrase with the bartending bank and TP-VQA grounds them with its skills.
    actions = ("pick up bottle", "place bottle on table", "wipe table")
    return make_synthetic_dataset(tmp_path_factory.mktemp("exp") / "data", episodes=12, image_size=32, actions=actions)


# ---- config -------------------------------------------------------------------------------------


def test_default_rows_cover_the_papers_tables():
    rows = {r.name: r for r in default_rows()}
    assert {"clip_mlp", "dino_mlp", "fino_net", "tp_vqa", "conditionnet"} <= set(rows)
    assert "model.use_state_transformer=false" in rows["no_state_transformer"].overrides
    assert "model.use_condition_transformer=false" in rows["no_condition_transformer"].overrides
    assert "model.use_consistency_loss=false" in rows["no_consistency"].overrides
    assert not rows["no_paraphrase"].paraphrase and "robustness" in rows["no_paraphrase"].tables
    assert rows["no_other_action"].overrides == ["data.other_action_prob=0"]
    assert set(rows["conditionnet"].tables) == {"quantitative", "ablation", "robustness"}
    assert not rows["tp_vqa"].seeded


def test_config_yaml_rows_by_name_and_errors(tmp_path):
    path = tmp_path / "e.yaml"
    path.write_text(
        "seeds: 1\nrows:\n  - conditionnet\n  - {name: fino_net, tables: [quantitative]}\n"
        "  - {name: wide, label: Wide, kind: triplet, overrides: [model.width=768]}\nfino: {epochs: 2}\n"
    )
    cfg = load_experiment_config(path)
    assert [r.name for r in cfg.rows] == ["conditionnet", "fino_net", "wide"] and cfg.fino.epochs == 2
    path.write_text("sedes: 2\n")
    with pytest.raises(ExperimentConfigError, match="sedes"):
        load_experiment_config(path)
    path.write_text("rows: [nonexistent]\n")
    with pytest.raises(ExperimentConfigError, match="unknown row"):
        load_experiment_config(path)
    with pytest.raises(ExperimentConfigError, match="kind"):
        load_experiment_config(None, {"rows": [{"name": "x", "label": "X", "kind": "magic"}]})


def test_shipped_experiment_configs_load():
    from pathlib import Path

    configs = sorted((Path(__file__).parents[1] / "configs" / "experiments").glob("*.yaml"))
    assert configs
    for path in configs:
        load_experiment_config(path)


# ---- paraphrase partition ------------------------------------------------------------------------


def test_paraphrase_partition_is_disjoint_and_seeded(tmp_path):
    from conditionnet.experiments.paraphrase_split import heldout_sentence, split_bank, write_bank
    from conditionnet.text.paraphrases import ParaphraseBank, load_paraphrase_bank

    bank = load_paraphrase_bank("bartending")
    a, b = split_bank(bank, 0.3, seed=0), split_bank(bank, 0.3, seed=0)
    assert a.train == b.train and a.eval == b.eval
    assert split_bank(bank, 0.3, seed=1).eval != a.eval
    for full, tr, ev in zip(bank.frames, a.train.frames, a.eval.frames):
        assert tr.variants[0] == full.template and set(tr.variants) | set(ev.variants) == set(full.variants)
        if len(full.variants) > 2:
            assert ev.variants and not set(ev.variants) & set(tr.variants)
    rng = __import__("numpy").random.default_rng(0)
    for action in ("pick up bottle", "pour juice into cup", "wipe table"):
        train_sentences = set(a.train.enumerate(action, 100000, rng))
        held = {heldout_sentence(a.eval, action, f"unit{i}") for i in range(30)}
        assert held and not held & train_sentences and action not in held
        assert heldout_sentence(a.eval, action, "u1") == heldout_sentence(a.eval, action, "u1")
    # The training half round-trips through YAML as a bank the trainer can load.
    path = write_bank(a.train, tmp_path / "train.yaml")
    assert ParaphraseBank.load(path).frames == tuple(
        sorted(a.train.frames, key=lambda f: -len(f.template.replace("{0}", "").replace("{1}", "")))
    )


# ---- the runner ------------------------------------------------------------------------------------


def _counting(calls):
    from conditionnet.experiments.runner import EXECUTORS

    return {
        k: (lambda ctx, row, seed, run_dir, _f=f: (calls.append((row.name, seed)), _f(ctx, row, seed, run_dir))[1])
        for k, f in EXECUTORS.items()
    }


def test_runner_trains_rows_per_seed_and_resumes(tiny_data, tmp_path):
    import yaml

    from conditionnet.experiments.runner import run_experiments

    cfg = tiny_config(rows=["conditionnet", "no_paraphrase", "fino_net"], latency={"enabled": False})
    out = tmp_path / "out"
    calls = []
    results = run_experiments(tiny_data, out, cfg, executors=_counting(calls))
    # seed-major: every row has seed 0 before any row starts seed 1 (a cut-short run covers every row)
    assert calls == [(r, s) for s in (0, 1) for r in ("conditionnet", "no_paraphrase", "fino_net")]
    for name, r in results.items():
        assert r["status"] == "done" and r["summary"]["canonical.anomaly.f1"]["n"] == 2, (name, r)
    assert "canonical.condition.f1" not in results["fino_net"]["summary"]  # FINO-Net: anomaly only
    assert "paraphrased.condition.f1" in results["no_paraphrase"]["summary"]
    m = json.loads((out / "runs" / "conditionnet" / "seed1" / "metrics.json").read_text())
    assert m["seed"] == 1 and m["canonical"]["condition"]["support"] > 0 and m["paraphrased"] is not None

    train_cfg = yaml.safe_load((out / "runs" / "no_paraphrase" / "seed0" / "config.yaml").read_text())
    assert train_cfg["data"]["paraphrase"] is False and train_cfg["seed"] == 0
    train_cfg = yaml.safe_load((out / "runs" / "conditionnet" / "seed1" / "config.yaml").read_text())
    assert train_cfg["data"]["paraphrase_bank"].endswith("paraphrases/train.yaml") and train_cfg["seed"] == 1
    assert train_cfg["model"]["width"] == 32  # per-model overrides reached the trainer

    assert (out / "runs" / "conditionnet" / "seed0" / "eval" / "report.md").exists()  # `conditionnet evaluate` output

    # The runner's own scoring (used for held-out paraphrases and the baselines) reproduces
    # `conditionnet evaluate` exactly on canonical text.
    from conditionnet.evaluation.scoring import score_units
    from conditionnet.experiments.runner import ExperimentContext, predict_triplet_model
    from conditionnet.runs import load_run

    ctx = ExperimentContext(tiny_data, tmp_path / "ctx", cfg)
    run = load_run(out / "runs" / "conditionnet" / "seed0")
    mine = score_units(
        predict_triplet_model(run.model, ctx.units("val"), ctx.token_source(), ctx.text_encoder().encode, amp="auto")
    )  # as evaluate_run
    m0 = json.loads((out / "runs" / "conditionnet" / "seed0" / "metrics.json").read_text())
    for task in ("anomaly", "condition"):
        for key in ("accuracy", "precision", "recall", "f1"):
            assert mine[task][key] == pytest.approx(m0["canonical"][task][key]), (task, key)

    tables = (out / "tables.md").read_text()
    for text in ("Table I", "Table III", "ConditionNET", "FINO-Net", "±", "| No |", "| Yes |", "2/2"):
        assert text in tables, text
    fino_line = next(line for line in tables.splitlines() if line.startswith("| FINO-Net |"))
    assert fino_line.count("–") == 4
    assert (out / "f1.png").stat().st_size > 1000

    # Re-run: nothing is retrained; deleting one run's metrics reruns only that run.
    calls.clear()
    run_experiments(tiny_data, out, cfg, executors=_counting(calls))
    assert calls == []
    (out / "runs" / "fino_net" / "seed1" / "metrics.json").unlink()
    run_experiments(tiny_data, out, cfg, executors=_counting(calls))
    assert calls == [("fino_net", 1)]


def test_ablations_clip_vqa_rows_and_latency(tiny_data, tmp_path):
    import yaml

    from conditionnet.experiments.runner import run_experiments

    clip = make_tiny_clip(tmp_path / "clip")
    vilt = make_tiny_vilt(tmp_path / "vilt")
    rows = [
        "no_state_transformer",
        "no_condition_transformer",
        "no_consistency",
        "dino_mlp",
        "clip_mlp",
        "tp_vqa",
        {"name": "dino_frame", "label": "DINO+MLP (frame path)", "kind": "dino_frame"},
    ]
    cfg = tiny_config(seeds=1, clip_path=str(clip), vqa_path=str(vilt), rows=rows)
    out = tmp_path / "out"
    results = run_experiments(tiny_data, out, cfg)
    for name, r in results.items():
        assert r["status"] == "done", (name, r)
    for name, key in (
        ("no_state_transformer", "use_state_transformer"),
        ("no_condition_transformer", "use_condition_transformer"),
        ("no_consistency", "use_consistency_loss"),
    ):
        assert yaml.safe_load((out / "runs" / name / "seed0" / "config.yaml").read_text())["model"][key] is False
        assert "paraphrased.condition.f1" in results[name]["summary"]  # Table II is validated on paraphrases
    assert yaml.safe_load((out / "runs" / "dino_mlp" / "seed0" / "config.yaml").read_text())["model_type"] == "dino_mlp"
    assert "paraphrased.condition.f1" not in results["dino_mlp"]["summary"]  # Table I only: canonical text
    tables = (out / "tables.md").read_text()
    for text in (
        "Table I",
        "Table II",
        "DINO+MLP",
        "w/o State Transformer",
        "w/o Condition Transformer",
        "w/o L_consistency",
        "CLIP+MLP",
        "TP-VQA",
        "Size and speed",
    ):
        assert text in tables, text
    latency = json.loads((out / "latency.json").read_text())
    labels = [r["label"] for r in latency["rows"]]
    assert any("w/o State Transformer" in label for label in labels) and "TP-VQA" in labels
    assert all("error" not in r and r["fp32"]["median"] > 0 and r["parameters"] > 0 for r in latency["rows"]), latency
    mtime = (out / "latency.json").stat().st_mtime_ns
    run_experiments(tiny_data, out, cfg)
    assert (out / "latency.json").stat().st_mtime_ns == mtime  # unchanged settings: reused


@pytest.mark.slow
def test_every_default_row_two_seeds(tiny_data, tmp_path):
    from conditionnet.experiments.runner import run_experiments

    cfg = tiny_config(clip_path=str(make_tiny_clip(tmp_path / "clip")), vqa_path=str(make_tiny_vilt(tmp_path / "vilt")))
    results = run_experiments(tiny_data, tmp_path / "out", cfg)
    assert all(r["status"] == "done" for r in results.values()), results
    assert len(results) == len(default_rows())


def test_rows_without_weights_are_reported_not_run(tiny_data, tmp_path, monkeypatch):
    from conditionnet.experiments.runner import run_experiments

    monkeypatch.delenv("CONDITIONNET_VQA_MODEL", raising=False)
    cfg = tiny_config(
        seeds=3, clip_path=str(tmp_path / "no-clip"), rows=["clip_mlp", "tp_vqa"], latency={"enabled": False}
    )
    calls = []
    results = run_experiments(tiny_data, tmp_path / "out", cfg, executors=_counting(calls))
    assert calls == [("clip_mlp", 0), ("tp_vqa", 0)]  # tried once per row, not once per seed
    assert results["clip_mlp"]["status"] == "not_run" and "CLIP" in results["clip_mlp"]["reason"]
    tables = (tmp_path / "out" / "tables.md").read_text()
    assert "| CLIP+MLP | not run: no CLIP weights on disk" in tables
    assert "| TP-VQA | not run: no VQA model on disk" in tables
    assert not (tmp_path / "out" / "runs" / "clip_mlp" / "seed0").exists()


def test_cli_tables_only_and_errors(tiny_data, tmp_path, capsys):
    from conditionnet.cli import main

    assert main(["experiments", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "dataset.json" in capsys.readouterr().err
    cfg_path = tmp_path / "e.yaml"
    cfg_path.write_text(
        "seeds: 1\nrows: [fino_net]\nlatency: {enabled: false}\n"
        "fino: {image_size: 40, filters: [4, 8, 8], head_hidden: 16, epochs: 1, batch_size: 4}\n"
    )
    out = tmp_path / "o"
    assert main(["experiments", "--data", str(tiny_data), "--out", str(out), "--config", str(cfg_path)]) == 0
    assert (out / "runs" / "fino_net" / "seed0" / "metrics.json").exists()
    (out / "tables.md").unlink()
    assert (
        main(["experiments", "--data", str(tiny_data), "--out", str(out), "--config", str(cfg_path), "--tables-only"])
        == 0
    )
    assert "FINO-Net" in (out / "tables.md").read_text()
    assert (
        main(["experiments", "--data", str(tiny_data), "--out", str(out), "--config", str(cfg_path), "--rows", "nope"])
        == 2
    )


def test_val_curves_plot_mean_over_seeds_keep_resumed_steps_once_and_skip_cut_lines(tmp_path):
    from conditionnet.experiments.tables import _val_curve, collect_val_curves, plot_val_curves

    head = "step,epoch,val_loss,val_accuracy\n"
    for seed, body in (
        (0, "16,0,1.1,0.40\n32,1,1.0,0.45\n32,1,0.9,0.50\n48,2,0.8\n"),
        (1, "16,0,1.1,0.30\n32,1,1.0,0.60\n"),
    ):
        logs = tmp_path / "runs" / "conditionnet" / f"seed{seed}" / "logs"
        logs.mkdir(parents=True)
        (logs / "val.csv").write_text(head + body)
        (logs.parent / "metrics.json").write_text("{}")
    (tmp_path / "runs" / "conditionnet" / "seed2" / "logs").mkdir(parents=True)  # in progress: left out
    (tmp_path / "runs" / "conditionnet" / "seed2" / "logs" / "val.csv").write_text(head + "16,0,1.1,0.9\n")
    (tmp_path / "runs" / "dino_mlp" / "seed0" / "logs").mkdir(parents=True)
    (tmp_path / "runs" / "dino_mlp" / "seed0" / "logs" / "val.csv").write_text(head)  # nothing logged
    (tmp_path / "runs" / "dino_mlp" / "seed0" / "metrics.json").write_text("{}")
    assert _val_curve(tmp_path / "runs" / "conditionnet" / "seed0" / "logs" / "val.csv") == {16: 0.40, 32: 0.50}
    results = {"conditionnet": {"label": "ConditionNET"}, "dino_mlp": {"label": "DINO+MLP"}}
    assert collect_val_curves(tmp_path, results) == {"ConditionNET": [{16: 0.40, 32: 0.50}, {16: 0.30, 32: 0.60}]}
    out = plot_val_curves(tmp_path, results, tmp_path / "val_accuracy.png")
    assert out is not None and out.stat().st_size > 1000
    assert plot_val_curves(tmp_path, {"dino_mlp": {"label": "DINO+MLP"}}, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_render_table_bold_best_ordering_and_not_run():
    from conditionnet.experiments.tables import kendall_tau, render_table

    def row(label, anom, cond, tables=("quantitative",), status="done", reason=None):
        summary = {}
        for task, v in (("anomaly", anom), ("condition", cond)):
            if v is not None:
                for k in ("accuracy", "precision", "recall", "f1"):
                    summary[f"canonical.{task}.{k}"] = {"mean": v, "std": 0.01, "n": 3}
        return {
            "label": label,
            "kind": "x",
            "tables": list(tables),
            "status": status,
            "reason": reason,
            "paraphrase": True,
            "seeds_done": 3,
            "seeds_expected": 3,
            "summary": summary,
        }

    results = {
        "conditionnet": row("ConditionNET", 0.9, 0.8),
        "dino_mlp": row("DINO+MLP", 0.95, 0.5),
        "fino_net": row("FINO-Net", 0.7, None),
        "clip_mlp": row("CLIP+MLP", None, None, status="not_run", reason="no CLIP weights"),
    }
    text = render_table(results, "quantitative")
    assert "| DINO+MLP | **0.95 ± 0.01** |" in text and "| ConditionNET | 0.90 ± 0.01 |" in text
    assert "| CLIP+MLP | not run: no CLIP weights |" in text
    assert "Anomaly F1 ordering — ours: DINO+MLP > ConditionNET > FINO-Net; paper: ConditionNET >" in text
    assert (
        "Condition F1 ordering — ours: ConditionNET > DINO+MLP; paper: ConditionNET > DINO+MLP (Kendall τ = +1.00)"
        in text
    )
    assert kendall_tau([1, 2, 3], [3, 2, 1]) == -1.0
    # a pair equal at two decimals is written "=" and is a tie for tau, not a discordant pair
    results = {
        "conditionnet": row("ConditionNET", 0.90, 0.7402, tables=("robustness",)),
        "no_paraphrase": row("no paraphrases", 0.80, 0.7405, tables=("robustness",)),
    }
    results["no_paraphrase"]["paraphrase"] = False
    for r in results.values():
        r["summary"] = {k.replace("canonical", "paraphrased"): v for k, v in r["summary"].items()}
    text = render_table(results, "robustness")
    assert "Condition F1 ordering — ours: No = Yes; paper: Yes > No (Kendall τ = +0.00)" in text
    assert kendall_tau([0.7402, 0.7405], [0.92, 0.89], tie=5e-3) == 0.0


def test_a_failing_row_is_recorded_and_the_rest_still_runs(tiny_data, tmp_path):
    from conditionnet.experiments.runner import EXECUTORS, run_experiments

    def boom(ctx, row, seed, run_dir):
        raise RuntimeError("kaput")

    cfg = tiny_config(seeds=1, rows=["clip_mlp", "fino_net"], latency={"enabled": False})
    results = run_experiments(tiny_data, tmp_path / "out", cfg, executors={"clip_mlp": boom})
    assert results["clip_mlp"]["status"] == "failed" and "kaput" in results["clip_mlp"]["reason"]
    assert results["fino_net"]["status"] == "done"
    assert "| CLIP+MLP | failed: RuntimeError: kaput |" in (tmp_path / "out" / "tables.md").read_text()
    assert "kaput" in (tmp_path / "out" / "runs" / "clip_mlp" / "error.log").read_text()
    results = run_experiments(tiny_data, tmp_path / "out", cfg, executors={"clip_mlp": EXECUTORS["fino_net"]})
    assert results["clip_mlp"]["status"] == "done"  # retried on the next invocation
