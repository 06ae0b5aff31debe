"""`evaluate_run`: score a trained run on its validation split and write metrics, tables and figures.

Condition learning: every pre and post frame of every validation (segment, camera), 3 classes, with the
canonical action text (or one seeded paraphrase per segment with text="paraphrased").
Anomaly detection: one binary decision per validation (segment, camera) from the anomaly rule in
`conditionnet.anomaly` over that segment's frame predictions; ground truth `segment.anomalous`.

Episodes: the run's validation split, or every episode of a dataset that shares none with the run (fresh
data; any dataset for a shipped model), or every episode with split="all" (`episodes_to_score`).

Outputs (OUT = RUN_DIR/eval, or RUN_DIR/eval-paraphrased for paraphrased text; for a shipped model
`pretrained:NAME`, whose folder is part of the package, DATA_DIR/eval-pretrained-NAME):
    OUT/metrics.json  OUT/report.md  OUT/confusion_condition.png  OUT/confusion_anomaly.png
    OUT/predictions.csv (per frame)  OUT/segments.csv (per segment/camera)  OUT/timelines/<ep>__<cam>.png
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np
import torch

from conditionnet.datasets import CONDITION_CLASSES, Dataset

from .anomaly import ANOMALY_CLASSES, predict_segment_anomaly
from .metrics import classification_metrics
from .plots import plot_confusion, plot_timeline

log = logging.getLogger(__name__)


def _paraphrase_texts(cfg, ds, units, cameras, text_encoder, bank_path: str | None = None) -> dict:
    """One deterministic paraphrase per (segment, camera), from the run's bank or `bank_path`."""
    from conditionnet.text import load_paraphrase_bank

    bank = load_paraphrase_bank(bank_path or cfg.data.paraphrase_bank or ds.info.suite)
    if bank is None:
        return {}
    actions = sorted({seg.action for _, _, seg in units})
    if not bank_path:  # an explicit bank (e.g. held-out paraphrases) is used as written
        bank = bank.checked(text_encoder, actions, cfg.data.min_cosine_verb, cfg.data.min_cosine_object)
    out = {}
    for eid, i, seg in units:
        for cam in cameras:
            digest = int.from_bytes(hashlib.blake2b(f"{eid}/{i}/{cam}".encode(), digest_size=4).digest(), "little")
            out[(eid, i, cam)] = bank.sample(seg.action, np.random.default_rng([cfg.seed, digest]))
    return out


def episodes_to_score(run_split: dict | None, ds, split: str | None, run_dir: Path) -> tuple[list[str], str]:
    """(episode ids, what was scored) for a run on dataset ``ds``; the choice is logged.

    On the run's own data (it shares episodes with the run's split): the run's ``split`` part (default val).
    On other data (no episode in common: fresh data, or any data for a shipped model, which carries no
    split): every episode, or with an explicit ``split`` that part of the dataset's own split.json.
    ``split="all"``: every episode of ``ds`` (warning if some trained the run).
    """
    ids = list(ds.episode_ids)
    seen = {e for part in (run_split or {}).values() if isinstance(part, list) for e in part}
    if split == "all":
        overlap = seen.intersection(ids) - set((run_split or {}).get("val", ()))
        if overlap:
            log.warning("split all: %d episode(s) of %s were used to train %s", len(overlap), ds.root, run_dir)
        return ids, "all"
    if not seen.intersection(ids):
        if split is None:
            log.info("%s shares no episode with the run %s: scoring all %d episodes", ds.root, run_dir, len(ids))
            return ids, "all"
        own = ds.split()
        if split not in own:
            raise FileNotFoundError(f"{ds.root / 'split.json'}: missing or has no {split!r} episodes")
        log.info("%s shares no episode with the run: scoring its own %s split (%d)", ds.root, split, len(own[split]))
        return [e for e in own[split] if e in set(ids)], f"dataset {split}"
    split = split or "val"
    if run_split is None or split not in run_split:
        raise FileNotFoundError(f"{run_dir / 'split.json'}: missing or has no {split!r} episodes")
    episode_ids = [e for e in run_split[split] if e in set(ids)]
    if len(episode_ids) < len(run_split[split]):
        log.warning(
            "%d %s episode(s) of the run's split are not in %s",
            len(run_split[split]) - len(episode_ids),
            split,
            ds.root,
        )
    return episode_ids, split


def segment_probabilities(predictor, source, eid: str, cam: str, segs, texts: dict, batch_size: int = 64) -> dict:
    """(frame, segment index) -> class probabilities for every labelled frame of ``segs`` (pairs of index and
    segment) of one episode camera, each segment judged with its text ``texts[(eid, index, cam)]``.

    The State Transformer runs once per frame however many segments label it; the Condition Transformer
    once per (frame, segment)."""
    text_of = lambda i: [texts[(eid, i, cam)]]  # noqa: E731 - one text per segment
    return _probabilities(predictor, source, eid, cam, segs, text_of, 1, batch_size)[0]


def sentence_probabilities(predictor, source, eid: str, cam: str, segs, sentences, batch_size: int = 64) -> list:
    """`segment_probabilities` with every segment judged by each of ``sentences`` in turn: one dict per
    sentence. The State Transformer still runs once per frame, so K sentences cost far less than K calls."""
    sentences = list(sentences)
    return _probabilities(predictor, source, eid, cam, segs, lambda i: sentences, len(sentences), batch_size)


def _probabilities(predictor, source, eid, cam, segs, text_of, k: int, batch_size: int) -> list[dict]:
    pairs = [(f, i) for i, seg in segs for f in sorted(seg.frame_labels())]
    frames = sorted({f for f, _ in pairs})
    row_of = {f: n for n, f in enumerate(frames)}
    probs: list[dict[tuple[int, int], np.ndarray]] = [{} for _ in range(k)]
    for start in range(0, len(frames), batch_size):
        chunk = frames[start : start + batch_size]
        if hasattr(source, "tokens_many"):
            tokens = source.tokens_many(eid, cam, chunk)
        else:
            tokens = torch.stack([torch.as_tensor(source.tokens(eid, cam, f)) for f in chunk])
        cls, feats = predictor.encode_state(tokens)
        chunk_pairs = [(f, i) for f, i in pairs if start <= row_of[f] < start + len(chunk)]
        idx = torch.tensor([row_of[f] - start for f, _ in chunk_pairs], dtype=torch.long)
        state = (cls[idx] if cls is not None else None, feats[idx])
        for j in range(k):
            emb = predictor.embed_actions([text_of(i)[j] for _, i in chunk_pairs]).unsqueeze(1)
            p = predictor.condition(state, emb)[:, 0]
            for (f, i), pr in zip(chunk_pairs, p):
                probs[j][(f, i)] = pr
    return probs


def _md_table(metrics: dict) -> str:
    lines = ["| task | accuracy | precision | recall | F1 | support |", "|---|---|---|---|---|---|"]
    for task, name in (("anomaly_detection", "anomaly detection"), ("condition_learning", "condition learning")):
        m = metrics[task]
        lines.append(
            f"| {name} | {m['accuracy']:.3f} | {m['precision']:.3f} | {m['recall']:.3f} | {m['f1']:.3f} | {m['support']} |"
        )
    return "\n".join(lines)


def _md_per_class(m: dict, title: str) -> str:
    lines = [
        f"**{title}** (rows: true, columns: predicted)",
        "",
        "| class | precision | recall | F1 | support |",
        "|---|---|---|---|---|",
    ]
    for name, v in m["per_class"].items():
        lines.append(f"| {name} | {v['precision']:.3f} | {v['recall']:.3f} | {v['f1']:.3f} | {v['support']} |")
    lines += ["", "| true \\ predicted | " + " | ".join(m["classes"]) + " |", "|---" * (len(m["classes"]) + 1) + "|"]
    for name, row in zip(m["classes"], m["confusion_matrix"]):
        lines.append(f"| {name} | " + " | ".join(str(v) for v in row) + " |")
    return "\n".join(lines)


def evaluate_run(
    run_dir: str | os.PathLike,
    data_dir: str | os.PathLike | None = None,
    text: str = "canonical",
    out_dir: str | os.PathLike | None = None,
    split: str | None = None,
    timelines: int = 4,
    batch_size: int = 64,
    token_source=None,
    text_encoder=None,
    progress: bool = True,
    paraphrase_bank: str | None = None,
    precision: str = "auto",
    texts_file: str | os.PathLike | None = None,
    text_normaliser: str | None = None,
) -> dict:
    """Score a run on `data_dir` and write its metrics and reports to `out_dir`; `text_normaliser` reads the action
    text through another normaliser folder, or "" the bare encoder (None: the run's own setting)."""
    from tqdm.auto import tqdm

    from conditionnet.features.loading import open_token_source
    from conditionnet.prediction import Predictor
    from conditionnet.runs import load_run

    if text not in ("canonical", "paraphrased"):
        raise ValueError(f"text must be 'canonical' or 'paraphrased', got {text!r}")
    from conditionnet.pretrained import shipped_name

    run = load_run(run_dir)
    cfg = run.config
    shipped = shipped_name(run_dir)
    run_dir = run.run_dir
    if data_dir is None:
        recorded = run_dir / "train_summary.json"
        data_dir = json.loads(recorded.read_text()).get("data_dir") if recorded.exists() else None
        if not data_dir:
            raise FileNotFoundError(f"{run_dir}: no dataset recorded in train_summary.json; pass --data DIR")
    data_dir = Path(data_dir)
    ds = Dataset(data_dir)
    episode_ids, split = episodes_to_score(run.split, ds, split, run_dir)
    cameras = list(cfg.data.cameras) or list(ds.info.cameras)
    predictor = Predictor.of_run(run, text_encoder=text_encoder, amp=precision, text_normaliser=text_normaliser)
    units = [(eid, i, seg) for eid in episode_ids for i, seg in enumerate(ds.meta(eid).segments)]
    texts = {(eid, i, cam): seg.action for eid, i, seg in units for cam in cameras}
    phrasings = None
    if texts_file is not None:  # checked before features are opened or built
        from .texts import load_texts

        phrasings = load_texts(texts_file, sorted({seg.action for _, _, seg in units}))
    source = token_source if token_source is not None else open_token_source(cfg, data_dir, ds, strict_settings=True)
    if text == "paraphrased":
        texts.update(_paraphrase_texts(cfg, ds, units, cameras, predictor.text_encoder, paraphrase_bank))
    name = "eval" if text == "canonical" else "eval-paraphrased"
    if out_dir is None and shipped:  # a shipped model's folder is part of the installed package: write by the data
        out_dir = data_dir / f"{name}-pretrained-{shipped}"
    out_dir = Path(out_dir) if out_dir else run_dir / name
    out_dir.mkdir(parents=True, exist_ok=True)

    y_true, y_pred, a_true, a_pred = [], [], [], []
    frame_rows, seg_rows, timeline_data = [], [], []
    bar = tqdm(total=len(episode_ids) * len(cameras), desc=f"evaluate ({text})", unit="ep-cam", disable=not progress)
    for eid in episode_ids:
        meta = ds.meta(eid)
        segs = list(enumerate(meta.segments))
        for cam in cameras:
            probs = segment_probabilities(predictor, source, eid, cam, segs, texts, batch_size)
            for i, seg in segs:
                labels = seg.frame_labels()
                pred = {f: int(np.argmax(probs[(f, i)])) for f in labels}
                for f, lab in sorted(labels.items()):
                    y_true.append(lab)
                    y_pred.append(pred[f])
                    pr = probs[(f, i)]
                    frame_rows.append(
                        [eid, cam, i, seg.action, f, seg.phase_of(f), lab, pred[f], *(f"{v:.4f}" for v in pr)]
                    )
                verdict = predict_segment_anomaly(pred, seg)
                a_true.append(int(seg.anomalous))
                a_pred.append(int(verdict.anomalous))
                seg_rows.append(
                    [
                        eid,
                        cam,
                        i,
                        seg.action,
                        seg.failure,
                        int(seg.anomalous),
                        int(verdict.anomalous),
                        verdict.phase or "",
                        "" if verdict.frame is None else verdict.frame,
                        texts[(eid, i, cam)],
                    ]
                )
                timeline_data.append((eid, cam, meta.num_frames, i, seg, pred, labels, verdict))
            bar.update(1)
    bar.close()

    metrics = {
        "anomaly_detection": classification_metrics(a_true, a_pred, ANOMALY_CLASSES),
        "condition_learning": classification_metrics(y_true, y_pred, CONDITION_CLASSES),
        "text": text,
        "paraphrase_bank": paraphrase_bank if text == "paraphrased" else None,
        "split": split,
        "averaging": "weighted",
        "episodes": len(episode_ids),
        "cameras": cameras,
        "run": str(run_dir),
        "data": str(data_dir),
        # where the action sentences were embedded: the encoder, and any adapter or text normaliser in front of it
        "text_encoder": predictor.text_encoder.source,
        "anomaly_rule": "8 consecutive mismatching frames per phase (all frames of a shorter phase); core ignored",
    }
    from conditionnet.fileio import write_json_atomic, write_text_atomic

    texts_md = ""
    if phrasings:
        from .texts import misread_phrasings, score_texts, texts_footer, texts_markdown, texts_summary

        total = sum(len(v) + 1 for v in phrasings.values())
        bar = tqdm(total=total, desc="evaluate (--texts)", unit="sentence", disable=not progress)
        text_rows = score_texts(predictor, source, ds, episode_ids, cameras, phrasings, batch_size, bar)
        bar.close()
        summary = texts_summary(text_rows)
        metrics["texts"] = {"file": str(texts_file), "summary": summary, "rows": text_rows}
        texts_md = texts_markdown(text_rows, summary)
        misread = misread_phrasings(predictor.text_encoder, phrasings)
        if misread is not None:
            metrics["texts"]["misread"] = misread
        write_text_atomic(out_dir / "texts.md", texts_md + texts_footer(predictor.text_encoder.source, misread))
    write_json_atomic(out_dir / "metrics.json", metrics)
    with open(out_dir / "predictions.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "episode",
                "camera",
                "segment",
                "action",
                "frame",
                "phase",
                "label",
                "predicted",
                *(f"p_{c}" for c in CONDITION_CLASSES),
            ]
        )
        w.writerows(frame_rows)
    with open(out_dir / "segments.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "episode",
                "camera",
                "segment",
                "action",
                "failure",
                "anomalous",
                "predicted_anomalous",
                "flagged_phase",
                "flagged_frame",
                "text",
            ]
        )
        w.writerows(seg_rows)
    plot_confusion(
        metrics["condition_learning"]["confusion_matrix"],
        CONDITION_CLASSES,
        f"condition learning ({text} text)",
        out_dir / "confusion_condition.png",
    )
    plot_confusion(
        metrics["anomaly_detection"]["confusion_matrix"],
        ANOMALY_CLASSES,
        "anomaly detection",
        out_dir / "confusion_anomaly.png",
    )
    pngs = _timelines(timeline_data, out_dir / "timelines", timelines)
    report = "\n\n".join(
        [
            f"# Evaluation of `{run_dir}` on `{data_dir}` ({split} split, {text} action text)",
            f"{len(episode_ids)} episodes, cameras {', '.join(cameras)}; weighted averages (scikit-learn `average='weighted'`).",
            _md_table(metrics),
            _md_per_class(metrics["condition_learning"], "Condition learning (frames)"),
            _md_per_class(metrics["anomaly_detection"], "Anomaly detection (segments x cameras)"),
            "![condition confusion](confusion_condition.png) ![anomaly confusion](confusion_anomaly.png)",
            "\n".join(f"![timeline](timelines/{p.name})" for p in pngs),
        ]
        + ([f"## Phrasings from `{texts_file}`", texts_md] if texts_md else [])
    )
    write_text_atomic(out_dir / "report.md", report + "\n")
    log.info("evaluation written to %s", out_dir)
    return metrics


def _timelines(data, folder: Path, count: int) -> list[Path]:
    """Timelines of a few episodes: anomalous ones first (the interesting cases), then normal ones."""
    by_ep: dict[tuple[str, str], list] = {}
    for item in data:
        by_ep.setdefault((item[0], item[1]), []).append(item)
    keys = sorted(by_ep, key=lambda k: (not any(it[4].anomalous for it in by_ep[k]), k))
    chosen, seen_eps = [], set()
    for k in keys:  # one camera per episode, for variety
        if k[0] not in seen_eps:
            chosen.append(k)
            seen_eps.add(k[0])
        if len(chosen) >= count:
            break
    paths = []
    for eid, cam in chosen:
        items = by_ep[(eid, cam)]
        rows = [
            {
                "action": f"{it[3]}: {it[4].action}",
                "pre": it[4].pre,
                "core": it[4].core,
                "post": it[4].post,
                "predicted": it[5],
                "expected": it[6],
                "anomaly_frame": it[7].frame,
                "anomalous_truth": it[4].anomalous,
            }
            for it in items
        ]
        paths.append(plot_timeline(eid, cam, items[0][2], rows, folder / f"{eid}__{cam}.png", CONDITION_CLASSES))
    return paths
