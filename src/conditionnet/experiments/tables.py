"""Results -> `results.json`, `tables.md` (shaped like the paper's Tables I-III) and `f1.png`."""

from __future__ import annotations

import json
import math
from pathlib import Path

from conditionnet.fileio import save_figure_atomic, write_json_atomic, write_text_atomic

from .config import ExperimentConfig

METRIC_KEYS = ("accuracy", "precision", "recall", "f1")
TASKS = ("anomaly", "condition")

#: The paper's figures, for reference beside ours ((Im)PerfectPour for Table I; combined data for II-III).
PAPER = {
    "quantitative": {
        "CLIP+MLP": ((0.86, 0.91, 0.86, 0.87), (0.93, 0.79, 0.77, 0.78)),
        "DINO+MLP": ((0.72, 0.88, 0.72, 0.74), (0.85, 0.74, 0.70, 0.72)),
        "FINO-Net": ((0.74, 0.80, 0.74, 0.74), None),
        "TP-VQA": ((0.76, 0.81, 0.90, 0.85), (0.44, 0.74, 0.17, 0.27)),
        "ConditionNET": ((0.97, 0.97, 0.97, 0.97), (0.99, 0.98, 0.97, 0.97)),
    },
    "ablation": {
        "w/o State Transformer": ((0.92, 0.92, 0.92, 0.92), (0.95, 0.92, 0.91, 0.91)),
        "w/o Condition Transformer": ((0.62, 0.73, 0.62, 0.63), (0.74, 0.67, 0.68, 0.68)),
        "w/o L_consistency": ((0.92, 0.93, 0.92, 0.93), (0.96, 0.92, 0.91, 0.92)),
        "ConditionNET": ((0.96, 0.97, 0.96, 0.96), (0.97, 0.92, 0.92, 0.92)),
    },
    "robustness": {
        "No": ((0.92, 0.92, 0.92, 0.92), (0.95, 0.90, 0.88, 0.89)),
        "Yes": ((0.96, 0.97, 0.96, 0.96), (0.97, 0.92, 0.92, 0.92)),
    },
}

TABLE_TITLES = {
    "quantitative": "Table I — Quantitative evaluation (validation split, canonical action text)",
    "ablation": "Table II — Ablation studies (validated with held-out paraphrased action text)",
    "robustness": "Table III — Robustness: paraphrasing during training? (validated with held-out paraphrases)",
}


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if not vals:
        return None, None
    m = sum(vals) / len(vals)
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return m, sd


def collect_results(out_dir: Path, cfg: ExperimentConfig) -> dict:
    """{row: {"label", "kind", "tables", "status", "reason", "seeds", "runs": [...], "summary": {...}}}."""
    from .config import METRICS, STATUS, seeds_for

    results = {}
    for row in cfg.rows:
        row_dir = Path(out_dir) / "runs" / row.name
        runs = []
        for seed in seeds_for(row, cfg.seeds):
            path = row_dir / f"seed{seed}" / METRICS
            if path.exists():
                runs.append(json.loads(path.read_text(encoding="utf-8")))
        status_path = row_dir / STATUS
        status = json.loads(status_path.read_text(encoding="utf-8")) if status_path.exists() else None
        summary = {}
        for mode in ("canonical", "paraphrased"):
            for task in TASKS:
                for key in METRIC_KEYS:
                    vals = [((r.get(mode) or {}).get(task) or {}).get(key) for r in runs]
                    m, sd = _mean_std(vals)
                    if m is not None:
                        summary[f"{mode}.{task}.{key}"] = {"mean": m, "std": sd, "n": sum(v is not None for v in vals)}
        expected = len(seeds_for(row, cfg.seeds))
        if status and not runs:
            state = status.get("status", "not_run")
        else:
            state = "done" if len(runs) == expected else "partial" if runs else "pending"
        results[row.name] = {
            "label": row.label,
            "kind": row.kind,
            "tables": row.tables,
            "status": state,
            "paraphrase": row.paraphrase,
            "reason": (status or {}).get("reason"),
            "seeds_done": len(runs),
            "seeds_expected": expected,
            "summary": summary,
            "parameters": next((r.get("parameters") for r in runs if r.get("parameters")), None),
        }
    return results


def _fmt(cell: dict | None, best: bool) -> str:
    if cell is None:
        return "–"
    text = f"{cell['mean']:.2f} ± {cell['std']:.2f}" if cell["n"] > 1 else f"{cell['mean']:.2f}"
    return f"**{text}**" if best else text


def _table_rows(results: dict, table: str) -> list[tuple[str, dict]]:
    rows = [(name, r) for name, r in results.items() if table in r["tables"]]
    if table == "robustness":  # the paper's order: No, then Yes
        rows.sort(key=lambda x: 1 if x[1].get("paraphrase", True) else 0)
    return rows


def _robustness_label(name: str, r: dict) -> str:
    return "Yes" if r.get("paraphrase", True) else "No"


def render_table(results: dict, table: str) -> str:
    mode = "canonical" if table == "quantitative" else "paraphrased"
    rows = _table_rows(results, table)
    if not rows:
        return ""
    cols = [f"{mode}.{task}.{k}" for task in TASKS for k in METRIC_KEYS]
    best = {}
    for c in cols:
        vals = [r["summary"][c]["mean"] for _, r in rows if c in r["summary"]]
        best[c] = max(vals) if vals else None
    first = (
        "Paraphrasing during training?" if table == "robustness" else ("Variant" if table == "ablation" else "Model")
    )
    lines = [
        f"### {TABLE_TITLES[table]}",
        "",
        f"| {first} | Anomaly Acc | Anomaly Pre | Anomaly Rec | Anomaly F1 | Condition Acc | Condition Pre | Condition Rec | Condition F1 | seeds |",
        "|---|" + "---:|" * 9,
    ]
    for name, r in rows:
        label = _robustness_label(name, r) if table == "robustness" else r["label"]
        if r["status"] in ("not_run", "failed"):
            lines.append(f"| {label} | {r['status'].replace('_', ' ')}: {r['reason']} |" + " |" * 8)
            continue
        if not r["summary"]:
            lines.append(f"| {label} | {r['status']} |" + " |" * 8)
            continue
        cells = [
            _fmt(
                r["summary"].get(c),
                best[c] is not None and c in r["summary"] and r["summary"][c]["mean"] >= best[c] - 1e-12,
            )
            for c in cols
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {r['seeds_done']}/{r['seeds_expected']} |")
    paper = PAPER[table]
    lines += [
        "",
        "Paper (F1, anomaly / condition): "
        + "; ".join(f"{k} {a[3]:.2f} / {'–' if c is None else f'{c[3]:.2f}'}" for k, (a, c) in paper.items())
        + ".",
    ]
    lines += ordering_lines(results, table)
    return "\n".join(lines) + "\n"


def _paper_key(table: str, name: str, r: dict) -> str | None:
    if table == "robustness":
        return _robustness_label(name, r)
    return r["label"] if r["label"] in PAPER[table] else None


# Scores closer than this are equal at the tables' two decimals: the ordering text writes "=" and
# Kendall's tau counts the pair as tied, so the two never disagree.
TIE = 5e-3


def _sign(d: float, tie: float) -> int:
    return 0 if abs(d) < tie else (1 if d > 0 else -1)


def kendall_tau(a: list[float], b: list[float], tie: float = 0.0) -> float | None:
    """Kendall's tau-a between two score lists over the same items (ties, |difference| < `tie`, count
    as neither concordant nor discordant)."""
    n = len(a)
    if n < 2:
        return None
    s = 0
    for i in range(n):
        for j in range(i + 1, n):
            s += _sign(a[i] - a[j], tie) * _sign(b[i] - b[j], tie)
    return s / (n * (n - 1) / 2)


def ordering_lines(results: dict, table: str) -> list[str]:
    """Our F1 ordering of the rows the paper also reports, beside the paper's, per task."""
    mode = "canonical" if table == "quantitative" else "paraphrased"
    out = []
    for t, task in enumerate(TASKS):
        ours, theirs = [], []
        for name, r in _table_rows(results, table):
            key = _paper_key(table, name, r)
            cell = r["summary"].get(f"{mode}.{task}.f1")
            ref = PAPER[table].get(key) if key else None
            if cell is None or ref is None or ref[t] is None:
                continue
            label = key if table == "robustness" else r["label"]
            ours.append((label, cell["mean"]))
            theirs.append((label, ref[t][3]))
        if len(ours) < 2:
            continue

        def fmt(items):
            ranked = sorted(items, key=lambda x: -x[1])
            text = ranked[0][0]
            for (_, prev), (k, v) in zip(ranked, ranked[1:]):
                text += (" = " if abs(prev - v) < TIE else " > ") + k
            return text

        tau = kendall_tau([v for _, v in ours], [v for _, v in theirs], tie=TIE)
        out.append(
            f"{task.capitalize()} F1 ordering — ours: {fmt(ours)}; paper: {fmt(theirs)} (Kendall τ = {tau:+.2f})."
        )
    return [""] + out if out else []


def _count(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n:,}"


def _runs_note(item: dict, latency: dict) -> str:
    runs = item.get("runs", latency["runs"])
    return f" ({runs} runs)" if runs != latency["runs"] else ""


def render_latency(latency: dict | None) -> str:
    if not latency:
        return ""
    lines = [
        "### Size and speed (this CPU)",
        "",
        f"Parameters that run every timestep (backbone + per-frame modules; text encoders excluded, "
        f"text is embedded once) and milliseconds per monitoring step: 1 frame x {latency['actions']} actions, "
        f"median (p10–p90) of {latency['runs']} runs, {latency['threads']} thread(s), {latency.get('cpu', 'CPU')}. "
        "Weights are random where the real ones are not needed: speed depends only on the architecture.",
        "",
        "| Model | Parameters / timestep | of which backbone | ms / step fp32 | ms / step bf16 | note |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for item in latency["rows"]:
        if item.get("error"):
            lines.append(f"| {item['label']} | – | – | – | – | not measured: {item['error']} |")
            continue

        def ms(k):
            v = item.get(k)
            if not v:
                return "emulated, not timed" if k == "bf16" and "bf16" in item else "–"
            return f"{v['median']:.1f} ({v['p10']:.1f}–{v['p90']:.1f})"

        lines.append(
            f"| {item['label']} | {_count(item['parameters'])} | {_count(item['backbone_parameters'])} | "
            f"{ms('fp32')} | {ms('bf16')} | {item.get('note', '')}{_runs_note(item, latency)} |"
        )
    lines += ["", "Paper: ConditionNET ≈30M parameters, 21 ± 18 ms per step with 6 actions on an RTX A4000 GPU."]
    return "\n".join(lines) + "\n"


def plot_f1(results: dict, path: Path) -> Path | None:
    """Grouped bars: anomaly and condition F1 (mean ± std over seeds) per row, one panel per table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tables = [t for t in ("quantitative", "ablation", "robustness") if _table_rows(results, t)]
    if not tables:
        return None
    fig, axes = plt.subplots(1, len(tables), figsize=(5.5 * len(tables), 4.2), squeeze=False)
    for ax, table in zip(axes[0], tables):
        mode = "canonical" if table == "quantitative" else "paraphrased"
        rows = _table_rows(results, table)
        labels = [_robustness_label(n, r) if table == "robustness" else r["label"] for n, r in rows]
        for k, (task, colour) in enumerate((("anomaly", "#4c72b0"), ("condition", "#dd8452"))):
            means, errs = [], []
            for _, r in rows:
                cell = r["summary"].get(f"{mode}.{task}.f1")
                means.append(cell["mean"] if cell else 0.0)
                errs.append(cell["std"] if cell else 0.0)
            xs = [i + (k - 0.5) * 0.38 for i in range(len(rows))]
            ax.bar(xs, means, 0.38, yerr=errs, capsize=3, color=colour, label=f"{task} F1")
        for i, (_, r) in enumerate(rows):
            if r["status"] in ("not_run", "failed"):
                ax.text(i, 0.02, r["status"].replace("_", " "), ha="center", va="bottom", rotation=90, fontsize=8)
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels(labels, rotation=25, ha="right", fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_title(TABLE_TITLES[table].split(" (")[0], fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("F1 (weighted)")
    axes[0][-1].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return save_figure_atomic(fig, path, dpi=120)


def _val_curve(csv_path: Path) -> dict[int, float]:
    """step -> validation accuracy from a run's logs/val.csv (a resumed run logs some steps twice: the
    last value wins)."""
    import csv

    curve: dict[int, float] = {}
    with open(csv_path, newline="", encoding="utf-8") as fh:
        for rec in csv.DictReader(fh):
            try:
                curve[int(rec["step"])] = float(rec["val_accuracy"])
            except (KeyError, TypeError, ValueError):
                continue  # a line cut short by a kill
    return curve


def collect_val_curves(out_dir: Path, results: dict) -> dict[str, list[dict[int, float]]]:
    """Row label -> one step -> validation accuracy curve per finished seed (rows without any left out)."""
    curves: dict[str, list[dict[int, float]]] = {}
    for name, r in results.items():
        # finished runs only, as in the tables: a run in progress would cut every seed's curve short
        runs = sorted(
            p
            for p in (Path(out_dir) / "runs" / name).glob("seed*/logs/val.csv")
            if (p.parent.parent / "metrics.json").exists()
        )
        found = [c for c in (_val_curve(p) for p in runs) if c]
        if found:
            curves[r["label"]] = found
    return curves


def plot_val_curves(out_dir: Path, results: dict, path: Path) -> Path | None:
    """Validation accuracy against training step per trained row: mean over seeds, band min-max.

    The tables give where each row ended; this shows whether it was still climbing there, which on a
    short schedule decides more of an ablation's score than the architecture does.
    """
    curves = collect_val_curves(out_dir, results)
    if not curves:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(9.5, 4.2))
    for label, runs in curves.items():
        steps = sorted(set.intersection(*(set(c) for c in runs)))  # steps every seed reached
        if not steps:
            continue
        vals = np.array([[c[s] for s in steps] for c in runs])
        (line,) = ax.plot(steps, vals.mean(0), label=f"{label} ({len(runs)} seed{'s' if len(runs) > 1 else ''})")
        if len(runs) > 1:
            ax.fill_between(steps, vals.min(0), vals.max(0), color=line.get_color(), alpha=0.15)
    ax.set_xlabel("training step")
    ax.set_ylabel("validation accuracy")
    ax.set_ylim(0, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return save_figure_atomic(fig, path, dpi=120)


def write_outputs(
    out_dir: Path, results: dict, latency: dict | None, cfg: ExperimentConfig, data_dir: str = ""
) -> None:

    out_dir = Path(out_dir)
    write_json_atomic(
        out_dir / "results.json", {"data": data_dir, "seeds": cfg.seeds, "rows": results, "latency": latency}
    )
    parts = [
        f"# Experiments on `{data_dir}`",
        "",
        f"Seeds per trained row: {cfg.seeds} (mean ± sample std). Anomaly detection: one verdict per "
        f"(segment, camera) from the {cfg.window}-consecutive-frame rule; condition learning: every pre/post "
        "frame; weighted averages (scikit-learn). Best value per column in bold. Paraphrased validation "
        f"text comes from a held-out {cfg.paraphrase_holdout:.0%} of each verb's and object's wordings "
        "(never seen in training).",
        "",
    ]
    if not (out_dir / "paraphrases" / "heldout.yaml").exists():
        parts += [
            "**No paraphrase bank for this dataset's suite**: the paraphrased columns (Tables II–III) "
            "use the canonical text, and no row was trained with paraphrases.",
            "",
        ]
    for table in ("quantitative", "ablation", "robustness"):
        text = render_table(results, table)
        if text:
            parts += [text, ""]
    lat = render_latency(latency)
    if lat:
        parts += [lat, ""]
    parts += ["![F1 per row](f1.png)", ""]
    if plot_val_curves(out_dir, results, out_dir / "val_accuracy.png") is not None:
        parts += [
            "Validation accuracy during training (mean over seeds; band: min–max). A row still climbing "
            "at its last step measures how fast it learns on this schedule, not where it ends.",
            "",
            "![Validation accuracy per step](val_accuracy.png)",
            "",
        ]
    write_text_atomic(out_dir / "tables.md", "\n".join(parts))
    plot_f1(results, out_dir / "f1.png")
