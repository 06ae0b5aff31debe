"""Your own phrasings (`conditionnet evaluate --texts FILE`): each sentence scored in place of the canonical text.

FILE is YAML, action (its canonical text) -> list of sentences:

    open drawer:                 # an action of the dataset, in its canonical text
      - pull the drawer open
      - slide the drawer out
    close drawer: [push the drawer shut, shut the drawer]

For every action and sentence, the action's segments (every camera) are judged with that sentence instead
of the canonical one: condition F1 over their labelled frames and anomaly F1 over the segments, beside the
canonical text's row on the same segments and a pooled row per action. The same file gives the monitor's
action texts (`conditionnet monitor --texts FILE`: the first sentence of each action).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conditionnet.datasets import CONDITION_CLASSES

from .anomaly import ANOMALY_CLASSES, predict_segment_anomaly
from .metrics import classification_metrics


class TextsFileError(ValueError):
    """A --texts file is unreadable or malformed; the message names the file, the key and the fix."""


def load_texts(path: str | Path, known_actions: list[str] | None = None) -> dict[str, list[str]]:
    """action -> sentences from a YAML file, checked; ``known_actions``: the actions the data holds."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TextsFileError(
            f"{path}: cannot read it ({exc.strerror}); pass a YAML file of action: [sentences]"
        ) from None
    except yaml.YAMLError as exc:
        raise TextsFileError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict) or not data:
        raise TextsFileError(
            f"{path}: expected a mapping of action text -> list of sentences, got {type(data).__name__}"
        )
    out: dict[str, list[str]] = {}
    for action, sentences in data.items():
        if isinstance(sentences, str):
            sentences = [sentences]
        if not isinstance(action, str) or not isinstance(sentences, list) or not sentences:
            raise TextsFileError(f"{path}: key {action!r}: give a non-empty list of sentences")
        bad = [s for s in sentences if not isinstance(s, str) or not s.strip()]
        if bad:
            raise TextsFileError(f"{path}: key {action!r}: sentences must be non-empty strings, got {bad[:3]}")
        action = " ".join(action.split())
        if known_actions is not None and action not in known_actions:
            raise TextsFileError(
                f"{path}: key {action!r} is not an action of the data; use one of: {', '.join(sorted(known_actions))}"
            )
        out[action] = [" ".join(s.split()) for s in sentences]
    return out


def score_texts(predictor, source, ds, episode_ids, cameras, phrasings: dict[str, list[str]], batch_size=64, bar=None):
    """One row per (action, sentence): the canonical text first, then each sentence, then all pooled."""
    from .report import sentence_probabilities

    rows = []
    for action, sentences in phrasings.items():
        units: dict[str, list] = {}
        for eid in episode_ids:
            segs = [(i, seg) for i, seg in enumerate(ds.meta(eid).segments) if seg.action == action]
            if segs:
                units[eid] = segs
        every = [action, *sentences]
        # per sentence: frame truth, frame prediction, segment truth, segment prediction
        scores: list[list[list[int]]] = [[[], [], [], []] for _ in every]
        for eid, segs in units.items():
            for cam in cameras:
                for sc, probs in zip(
                    scores, sentence_probabilities(predictor, source, eid, cam, segs, every, batch_size)
                ):
                    _collect(sc, segs, probs)
        pooled: list[list[int]] = [[], [], [], []]
        for sentence, sc in zip(every, scores):
            if bar is not None:
                bar.update(1)
            rows.append(_row(action, sentence, "canonical" if sentence == action else "phrasing", sc))
            if sentence != action:
                pooled = [p + s for p, s in zip(pooled, sc)]
        if sentences:
            rows.append(_row(action, f"(all {len(sentences)} phrasings)", "pooled", pooled))
    return rows


def _collect(scores, segs, probs) -> None:
    for i, seg in segs:
        labels = seg.frame_labels()
        pred = {f: int(np.argmax(probs[(f, i)])) for f in labels}
        scores[0] += [labels[f] for f in sorted(labels)]
        scores[1] += [pred[f] for f in sorted(labels)]
        scores[2].append(int(seg.anomalous))
        scores[3].append(int(predict_segment_anomaly(pred, seg).anomalous))


def _row(action: str, sentence: str, kind: str, scores) -> dict:
    cond = classification_metrics(scores[0], scores[1], CONDITION_CLASSES)
    anom = classification_metrics(scores[2], scores[3], ANOMALY_CLASSES)
    return {
        "action": action,
        "sentence": sentence,
        "kind": kind,
        "condition_f1": cond["f1"],
        "anomaly_f1": anom["f1"],
        "frames": len(scores[0]),
        "segments": len(scores[2]),
    }


#: A phrasing counts as robust when its condition F1 is at most this far below its action's canonical text.
ROBUST_TOLERANCE = 0.02


def texts_summary(rows: list[dict], tolerance: float = ROBUST_TOLERANCE) -> dict:
    """How many phrasings score within ``tolerance`` of their canonical row, the mean Δ and the worst one."""
    canonical = {r["action"]: r["condition_f1"] for r in rows if r["kind"] == "canonical"}
    deltas = []
    for r in rows:
        base, f1 = canonical[r["action"]], r["condition_f1"]
        if r["kind"] == "phrasing" and _finite(base) and _finite(f1):  # no labelled frames: not counted
            deltas.append((f1 - base, r))
    if not deltas:
        return {"tolerance": tolerance, "phrasings": 0, "within": 0, "mean_delta": None, "worst": None}
    worst_delta, worst = min(deltas, key=lambda x: x[0])
    return {
        "tolerance": tolerance,
        "phrasings": len(deltas),
        "within": sum(d >= -tolerance for d, _ in deltas),
        "mean_delta": float(np.mean([d for d, _ in deltas])),
        "worst": {"action": worst["action"], "sentence": worst["sentence"], "delta": float(worst_delta)},
    }


def summary_line(summary: dict) -> str:
    if not summary["phrasings"]:
        return "No phrasing had labelled frames to score."
    w = summary["worst"]
    return (
        f"{summary['within']}/{summary['phrasings']} phrasings within {summary['tolerance']} of the canonical "
        f"condition F1; mean Δ {summary['mean_delta']:+.3f}; worst {w['delta']:+.3f} "
        f'({w["action"]}: "{w["sentence"]}").'
    )


def texts_markdown(rows: list[dict], summary: dict) -> str:
    """The per-sentence table under `summary`'s line (`texts_summary(rows)`)."""
    canonical = {r["action"]: r for r in rows if r["kind"] == "canonical"}
    lines = [
        summary_line(summary),
        "",
        "| action | sentence | condition F1 | Δ vs canonical | anomaly F1 | frames | segment × camera |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        base = canonical[r["action"]]["condition_f1"]
        delta = "" if r["kind"] == "canonical" else f"{r['condition_f1'] - base:+.3f}"
        name = f"*{r['sentence']}* (canonical)" if r["kind"] == "canonical" else r["sentence"]
        lines.append(
            f"| {r['action']} | {name} | {_num(r['condition_f1'])} | {delta} | {_num(r['anomaly_f1'])} "
            f"| {r['frames']} | {r['segments']} |"
        )
    return "\n".join(lines)


def _finite(v) -> bool:
    return v is not None and v == v


def _num(v) -> str:
    return f"{v:.3f}" if _finite(v) else "n/a"


def misread_phrasings(encoder, phrasings: dict[str, list[str]]) -> list[dict] | None:
    """With a text normaliser (`encoder` a `NormalisedTextEncoder`), the phrasings it reads as another action
    than their own, each with the action it reads and the cosine; None without one."""
    from conditionnet.encoders.text import NormalisedTextEncoder

    if not isinstance(encoder, NormalisedTextEncoder):
        return None
    pairs = [(action, sentence) for action, sentences in phrasings.items() for sentence in sentences]
    readings = encoder.readings([sentence for _, sentence in pairs])
    return [
        {"action": action, "sentence": sentence, "read_as": read, "cosine": round(cosine, 4)}
        for (action, sentence), (read, cosine) in zip(pairs, readings)
        if read != " ".join(action.split())
    ]


def texts_footer(source: str, misread: list[dict] | None) -> str:
    """The lines under the per-sentence table: what embedded the sentences, and what a normaliser misread."""
    lines = ["", "", f"Sentences embedded by {source}."]
    if misread is not None:
        lines.append(f"The text normaliser reads {len(misread)} of them as another action than their own.")
        lines += [
            f"- {m['sentence']!r} ({m['action']}): read as {m['read_as']!r}, cosine {m['cosine']:.2f}" for m in misread
        ]
    return "\n".join(lines) + "\n"
