"""`conditionnet evaluate --run RUN_DIR [--data DIR] [--text canonical|paraphrased]`."""

from __future__ import annotations

from conditionnet.scripts import (
    add_precision_argument,
    add_run_argument,
    add_text_normaliser_argument,
    add_threads_argument,
    apply_threads,
    text_normaliser_errors,
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="score a run (its validation split, or every episode of data it never saw): anomaly detection + condition learning",
        description="Writes RUN_DIR/eval/ (or eval-paraphrased/): metrics.json, report.md, confusion-matrix "
        "PNGs, per-frame predictions.csv, segments.csv and timelines/*.png.",
    )
    add_run_argument(p)
    p.add_argument(
        "--data",
        default=None,
        help="dataset directory (default: the one the run was trained on; needed for pretrained:NAME)",
    )
    p.add_argument(
        "--text",
        choices=("canonical", "paraphrased"),
        default="canonical",
        help="action text at evaluation: canonical (paper) or one seeded paraphrase per segment",
    )
    p.add_argument(
        "--paraphrase-bank",
        default=None,
        help="with --text paraphrased: a paraphrase bank YAML to draw from (used as written; default: "
        "the run's bank after its meaning check); one deterministic paraphrase per (segment, camera)",
    )
    p.add_argument(
        "--texts",
        default=None,
        metavar="FILE",
        help="YAML of action -> list of sentences: also score each sentence in place of the canonical text "
        "(OUT/texts.md, F1 per sentence and per action beside the canonical row)",
    )
    p.add_argument(
        "--split",
        default=None,
        help="split part to score. Default: the run's val split on its own data; every episode of data it "
        "shares no episode with (fresh data; any data for pretrained:NAME), where --split val|train takes "
        "that part of the dataset's own split.json; all: every episode",
    )
    p.add_argument(
        "--out",
        default=None,
        help="output folder (default RUN_DIR/eval or RUN_DIR/eval-paraphrased; DATA/eval-pretrained-NAME for a shipped model)",
    )
    p.add_argument("--timelines", type=int, default=4, help="number of episode timeline PNGs")
    add_text_normaliser_argument(p)
    add_threads_argument(p)
    add_precision_argument(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.evaluation import evaluate_run
    from conditionnet.evaluation.report import _md_table
    from conditionnet.evaluation.texts import TextsFileError
    from conditionnet.runs import RunError

    apply_threads(args)
    try:
        with text_normaliser_errors(args):
            metrics = evaluate_run(
                args.run,
                args.data,
                text=args.text,
                out_dir=args.out,
                split=args.split,
                timelines=args.timelines,
                paraphrase_bank=args.paraphrase_bank,
                precision=args.precision,
                texts_file=args.texts,
                text_normaliser=args.text_normaliser,
            )
    except (RunError, TextsFileError) as exc:
        raise CLIError(str(exc)) from None
    print(_md_table(metrics))
    if "texts" in metrics:
        from conditionnet.evaluation.texts import summary_line

        print(summary_line(metrics["texts"]["summary"]))
    return 0
