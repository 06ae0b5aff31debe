"""`conditionnet data ...`: inspect, prepare, import and export datasets; start, split and adapt to paraphrase banks."""

from __future__ import annotations

import argparse
import os


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "data", help="validate, summarise, split, import, export datasets; starter paraphrase banks"
    )
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION", required=True)

    p = sub.add_parser("validate", help="check every episode; report problems; exit 1 if any error")
    p.add_argument("dir", help="dataset directory")
    p.add_argument("--no-frames", action="store_true", help="check metadata only (do not decode videos)")
    p.set_defaults(func=_validate)

    p = sub.add_parser(
        "info",
        help="counts per action, success/failure, failure kind, class balance and phase lengths (table + PNG)",
    )
    p.add_argument("dir", help="dataset directory")
    p.add_argument("--plot", help="PNG of the class balance and phase lengths (default DIR/info.png)")
    p.add_argument("--no-plot", action="store_true", help="print the tables only")
    p.set_defaults(func=_info)

    p = sub.add_parser("split", help="write a seeded, stratified train/val split (split.json)")
    p.add_argument("dir", help="dataset directory")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-ratio", type=float, default=0.7)
    p.set_defaults(func=_split)

    _add_import_parser(sub)
    _add_export_parser(sub)
    _add_paraphrases_parser(sub)
    _add_holdout_parser(sub)
    _add_adapt_text_parser(sub)


def _add_export_parser(sub) -> None:
    p = sub.add_parser(
        "export",
        help="write a dataset as a LeRobotDataset v3.0 with its segments and condition labels",
        description="Export a conditionnet dataset as a LeRobotDataset (codebase v3.0): parquet frame table, one "
        "concatenated H.264 MP4 per camera, the action segments as LeRobot subtasks, per-frame phase and condition "
        "label columns (docs/import.md, 'Export to LeRobot'). `data import --format lerobot` reads it back.",
    )
    p.add_argument("dir", help="dataset directory")
    p.add_argument("--format", required=True, choices=("lerobot",), help="target layout")
    p.add_argument("--out", required=True, help="folder to create (must not exist, or be empty)")
    p.add_argument("--episodes", nargs="*", default=None, metavar="ID", help="only these episode ids")
    p.add_argument("--crf", type=int, default=12, help="H.264 quality, 0 (lossless) to 51 (default %(default)s)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_export)


def _add_import_parser(sub) -> None:
    from conditionnet.importers import ENCODER_SIZE, FORMATS

    p = sub.add_parser(
        "import",
        help="import real recordings (FAILURE, INVERSE_TAS, REASSEMBLE, LeRobot, a folder) as a dataset",
        description="Import robot recordings into a conditionnet dataset. Layouts and the segments CSV: "
        "docs/import.md. Frames are scaled (shorter side to --size) and centre-cropped square.",
    )
    p.add_argument("src", help="source folder (REASSEMBLE: an .h5 file or a folder of them)")
    p.add_argument("--format", required=True, choices=FORMATS, help="source layout")
    p.add_argument("--out", required=True, help="dataset directory to write (an existing one is resumed)")
    p.add_argument("--segments", help="segments CSV: action text, phase boundaries, success (docs/import.md)")
    p.add_argument("--fps", type=float, help="frame rate of the dataset; higher-rate sources are subsampled")
    p.add_argument("--cameras", help="comma-separated cameras to import (default: those every episode has)")
    p.add_argument("--size", type=int, default=ENCODER_SIZE, help="square frame size (default: %(default)s)")
    p.add_argument("--video", choices=("mp4", "png"), default="mp4", help="frame storage (default: %(default)s)")
    p.add_argument("--suite", help="suite name written to dataset.json (default: the format name)")
    p.add_argument(
        "--level",
        choices=("low", "high", "both"),
        default="low",
        help="reassemble: which segments become actions (default: %(default)s = low-level skills)",
    )
    p.add_argument(
        "--background",
        help="tas: comma-separated labels that are not actions (default: no_action,background,idle,none,sil,null,bg)",
    )
    p.add_argument(
        "--keep-going", action="store_true", help="skip (and report) an episode with bad frames instead of stopping"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the train/val split written after importing")
    p.set_defaults(func=_import)


def _import(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.datasets import DatasetFormatError
    from conditionnet.importers import ImportInputError, import_dataset
    from conditionnet.importers.report import REPORT_FILE

    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    try:
        report = import_dataset(
            args.format,
            args.src,
            args.out,
            segments=args.segments,
            fps=args.fps,
            cameras=split(args.cameras),
            size=args.size,
            video=args.video,
            suite=args.suite,
            keep_going=args.keep_going,
            level=args.level,
            background=split(args.background),
            split_seed=args.seed,
        )
    except (ImportInputError, DatasetFormatError) as exc:
        raise CLIError(str(exc)) from None
    print(report.summary())
    print(f"report: {args.out}/{REPORT_FILE}; check with `conditionnet data validate {args.out}`")
    return 0


def _export(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.datasets import Dataset, DatasetFormatError
    from conditionnet.importers import ImportInputError
    from conditionnet.importers.export_lerobot import export_lerobot

    if not 0 <= args.crf <= 51:
        raise CLIError(f"data export --crf: {args.crf} is outside 0..51 (H.264 quality; default 12)")
    try:
        if args.episodes:
            unknown = sorted(set(args.episodes) - set(Dataset(args.dir).episode_ids))
            if unknown:
                raise CLIError(f"data export --episodes: not in {args.dir}: {', '.join(unknown)}")
        report = export_lerobot(
            args.dir, args.out, episode_ids=args.episodes, crf=args.crf, progress=not args.no_progress
        )
    except (ImportInputError, DatasetFormatError, FileNotFoundError) as exc:
        raise CLIError(str(exc)) from None
    print(report.summary())
    print(f"read it back with `conditionnet data import --format lerobot {args.out} --out DIR`")
    return 0


def _validate(args: argparse.Namespace) -> int:
    from conditionnet.datasets.progress import progress
    from conditionnet.datasets.validate import validate_dataset
    from conditionnet.features.store import cache_problems

    problems = validate_dataset(
        args.dir,
        check_frames=not args.no_frames,
        progress=lambda ids: progress(ids, desc="validate", unit="episode", leave=False),
    )
    problems += cache_problems(args.dir)  # the feature cache is optional: warnings only
    errors = [p for p in problems if p.severity == "error"]
    for p in problems:
        print(p)
    warnings = len(problems) - len(errors)
    print(f"{args.dir}: {len(errors)} error(s), {warnings} warning(s)")
    return 1 if errors else 0


def _info(args: argparse.Namespace) -> int:
    from pathlib import Path

    from conditionnet.datasets import Dataset
    from conditionnet.datasets.summary import PLOT_FILE, markdown_tables, plot_summary, summarize

    ds = Dataset(args.dir)
    s = summarize(ds)
    info = ds.info
    print(
        f"dataset {ds.root}  suite={info.suite}  fps={info.fps:g}  cameras={','.join(info.cameras)}  "
        f"image={info.image_size[0]}x{info.image_size[1]}  format v{info.version}"
    )
    print(f"episodes: {s.episodes}  frames per camera: {s.frames}  segments: {sum(s.outcome.values())}")
    print(f"success: {s.outcome['success']}  failure: {s.outcome['failure']}")
    totals = s.label_totals()
    print("labelled frames: " + ", ".join(f"{c} {n}" for c, n in totals.items()))
    print("")
    print("\n".join(markdown_tables(s)))
    try:
        split = ds.split()
        print(f"\nsplit (seed {split.get('seed')}): train {len(split['train'])}, val {len(split['val'])}")
    except FileNotFoundError:
        print("\nsplit: none (run `conditionnet data split DIR`)")
    if not args.no_plot:
        plot = Path(args.plot) if args.plot else ds.root / PLOT_FILE
        try:
            print(f"plot: {plot_summary(s, plot, title=f'{ds.root.name}: {s.episodes} episodes')}")
        except OSError as exc:  # a read-only dataset still gets its table
            print(f"plot: not written ({exc}); pass --plot PATH to write it elsewhere")
    return 0


def _split(args: argparse.Namespace) -> int:
    from conditionnet.datasets import Dataset, make_split, write_split

    ds = Dataset(args.dir)
    if len(ds) == 0:
        from conditionnet.cli import CLIError

        raise CLIError(f"{args.dir}: no episodes to split")
    split = make_split(ds, seed=args.seed, train_ratio=args.train_ratio)
    path = write_split(ds.root, split)
    print(f"wrote {path}: train {len(split['train'])}, val {len(split['val'])} (seed {args.seed})")
    return 0


def _add_paraphrases_parser(sub) -> None:
    p = sub.add_parser(
        "paraphrases", help="start a paraphrase bank for a suite from its verbs and objects (docs/suites.md)"
    )
    p.add_argument("--suite", required=True, metavar="NAME|FILE", help="a packaged suite or a suite YAML file")
    p.add_argument("--out", required=True, metavar="BANK.yaml", help="the bank file to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=_paraphrases)


def _paraphrases(args: argparse.Namespace) -> int:
    from pathlib import Path

    from conditionnet.cli import CLIError
    from conditionnet.fileio import write_text_atomic
    from conditionnet.suites import SuiteError, load_suite
    from conditionnet.text import check_covers, dump_bank, starter_bank

    try:
        suite = load_suite(args.suite)
    except (SuiteError, FileNotFoundError) as exc:
        raise CLIError(f"--suite: {exc}") from None
    out = Path(args.out)
    if out.exists() and not args.force:
        raise CLIError(f"--out {out}: exists; pass --force to replace it or choose another path")
    bank = starter_bank(suite.name, suite.actions, suite.objects)
    try:
        check_covers(bank, suite.actions)
    except ValueError as exc:
        raise CLIError(f"{suite.source}: actions: {exc}") from None
    write_text_atomic(out, dump_bank(bank, suite.source))
    print(f"wrote {out}: {len(bank['verbs'])} verb frames, {len(bank['objects'])} objects from suite {suite.name!r}")
    print(f"add `paraphrases: {out}` (relative to the suite file) to {suite.source} to train with it")
    return 0


def _add_holdout_parser(sub) -> None:
    p = sub.add_parser(
        "holdout-phrasings",
        help="split a paraphrase bank into a training half and held-out wordings, with a --texts file of the latter",
        description=(
            "Shuffle each verb frame's and each object's variants (seeded) and hold out --holdout of them. Writes "
            "OUT/train_bank.yaml (train with data.paraphrase_bank=OUT/train_bank.yaml), OUT/heldout_bank.yaml and "
            "OUT/heldout_texts.yaml: --per-action sentences per action made only from held-out wordings, none of "
            "which the training half can make (conditionnet evaluate --texts OUT/heldout_texts.yaml)."
        ),
    )
    p.add_argument("--suite", required=True, metavar="NAME|FILE", help="the suite whose actions and bank to use")
    p.add_argument("--bank", default=None, metavar="NAME|FILE", help="the bank to split (default: the suite's)")
    p.add_argument("--holdout", type=float, default=0.2, help="share of variants held out (default 0.2)")
    p.add_argument("--per-action", type=int, default=4, help="held-out sentences per action (default 4)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the three files into")
    p.set_defaults(func=_holdout_phrasings)


def _suite_and_bank(args: argparse.Namespace):
    """The suite of `--suite` and the bank of `--bank` (default: the suite's); a CLIError naming the option."""
    from conditionnet.cli import CLIError
    from conditionnet.suites import SuiteError, load_suite
    from conditionnet.text import load_paraphrase_bank

    try:
        suite = load_suite(args.suite)
    except (SuiteError, FileNotFoundError) as exc:
        raise CLIError(f"--suite: {exc}") from None
    try:
        bank = load_paraphrase_bank(args.bank or args.suite)
    except (OSError, ValueError) as exc:
        raise CLIError(f"--bank: {exc}") from None
    if bank is None and args.bank:
        raise CLIError(f"--bank {args.bank}: not a bank file, suite name or suite file; pass one of those")
    if bank is None:
        raise CLIError(f"suite {suite.name!r} has no paraphrase bank; start one with `conditionnet data paraphrases`")
    return suite, bank


def _holdout_phrasings(args: argparse.Namespace) -> int:
    from pathlib import Path

    import yaml

    from conditionnet.cli import CLIError
    from conditionnet.experiments.paraphrase_split import holdout_phrasings, split_bank, write_bank
    from conditionnet.fileio import write_text_atomic

    if not 0.0 < args.holdout < 1.0:
        raise CLIError(f"--holdout must be in (0, 1), got {args.holdout}")
    if args.per_action < 1:
        raise CLIError(f"--per-action must be >= 1, got {args.per_action}")
    suite, bank = _suite_and_bank(args)
    split = split_bank(bank, args.holdout, args.seed)
    actions = [a.text for a in suite.actions]
    texts = holdout_phrasings(split, actions, args.per_action, args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_bank(split.train, out / "train_bank.yaml")
    write_bank(split.eval, out / "heldout_bank.yaml")
    header = (
        f"# Wordings held out of {bank.name} (--holdout {args.holdout}, --seed {args.seed}): made only from the\n"
        "# held-out half, and none of them a sentence the training half can make. Train with\n"
        f"#   data.paraphrase_bank={out / 'train_bank.yaml'}\n# and score with `conditionnet evaluate --texts` this file.\n"
    )
    write_text_atomic(out / "heldout_texts.yaml", header + yaml.safe_dump(texts, sort_keys=False, allow_unicode=True))
    missing = [a for a in actions if a not in texts]
    print(
        f"wrote {out}/train_bank.yaml, heldout_bank.yaml and heldout_texts.yaml ({sum(map(len, texts.values()))} sentences)"
    )
    if missing:
        print(f"no held-out sentence for: {', '.join(missing)} (the bank does not cover them)")
    return 0


def _add_adapt_text_parser(sub) -> None:
    from conditionnet.training.configuration_text_adapt import OBJECTIVES, TextAdaptConfig

    d = TextAdaptConfig()
    p = sub.add_parser(
        "adapt-text",
        help="fine-tune the text encoder on a suite's paraphrase bank so each action's wordings embed together",
        description=(
            "Fine-tune a sentence-transformers text encoder (MiniLM or MPNet) with a supervised contrastive loss on "
            "the sentences a training run draws from the bank (docs/training.md, 'Adapting the text encoder'). "
            "By default it trains a LoRA adapter (a folder of about 1 MB; --lora-rank 0 fine-tunes every weight and "
            "writes a whole sentence-transformers folder, with --lr 2e-5). Train with features.text_encoder=ENCODER "
            "features.text_path=OUT. --check FILE (a --texts YAML of phrasings kept out of the bank) reports how "
            "many of its sentences the embedding alone assigns to the right action, before and after."
        ),
    )
    p.add_argument("--suite", required=True, metavar="NAME|FILE", help="the suite whose actions to adapt to")
    p.add_argument("--bank", default=None, metavar="NAME|FILE", help="paraphrase bank (default: the suite's)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the adapted encoder into")
    p.add_argument("--encoder", choices=("minilm", "mpnet"), default=d.encoder, help="default %(default)s")
    p.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default=d.objective,
        help=(
            "contrast: pull each action's wordings together (train a model on it: features.text_path=OUT); "
            "canonical: move each wording onto the unadapted encoder's embedding of its action's canonical "
            "sentence, a text normaliser a model trained on that encoder uses as it is "
            "(features.text_normaliser=OUT). Default %(default)s"
        ),
    )
    p.add_argument(
        "--source", default=None, metavar="DIR", help="the encoder's folder (default: found as training finds it)"
    )
    p.add_argument(
        "--lora-rank", type=int, default=d.lora_rank, help="LoRA rank; 0 fine-tunes every weight (default %(default)s)"
    )
    p.add_argument("--steps", type=int, default=d.steps, help="default %(default)s")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help="sentences per step (default %(default)s)")
    p.add_argument("--lr", type=float, default=d.lr, help="AdamW learning rate (default %(default)s)")
    p.add_argument("--temperature", type=float, default=d.temperature, help="default %(default)s")
    p.add_argument("--per-action", type=int, default=d.per_action, help="sentences per action (default %(default)s)")
    p.add_argument(
        "--mix-share",
        type=float,
        default=d.mix_share,
        help="share of sentences given a clause naming another action, keeping their label (default %(default)s)",
    )
    p.add_argument(
        "--min-cosine",
        type=float,
        default=d.min_cosine_verb,
        metavar="C",
        help="the bank's meaning check: drop verb and object variants whose sentence is further than cosine C "
        "from the canonical one under the unadapted encoder; 0 keeps every variant (default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument(
        "--check", action="append", default=[], metavar="TEXTS.yaml", help="phrasings to read out (repeatable)"
    )
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_adapt_text)


def _adapt_text(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.datasets.progress import progress
    from conditionnet.encoders.onnx_import import sha256_file
    from conditionnet.encoders.text import TextEncoderNotFoundError, sentence_transformer_dir
    from conditionnet.evaluation.texts import TextsFileError, load_texts
    from conditionnet.training.configuration_text_adapt import TextAdaptConfig, TextAdaptError
    from conditionnet.training.text_adapt import adapt_text_encoder

    cfg = TextAdaptConfig(
        encoder=args.encoder,
        objective=args.objective,
        lora_rank=args.lora_rank,
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        temperature=args.temperature,
        per_action=args.per_action,
        mix_share=args.mix_share,
        seed=args.seed,
        min_cosine_verb=args.min_cosine,
        min_cosine_object=args.min_cosine,
    )
    try:
        cfg.validate()
    except TextAdaptError as exc:
        raise CLIError(str(exc)) from None
    suite, bank = _suite_and_bank(args)
    actions = [a.text for a in suite.actions]
    check: dict[str, list[str]] = {}
    try:
        for path in args.check:
            for action, sentences in load_texts(path, actions).items():
                check.setdefault(action, []).extend(sentences)
        source = sentence_transformer_dir(args.encoder, args.source)
    except (TextsFileError, TextEncoderNotFoundError) as exc:
        raise CLIError(str(exc)) from None
    bank_file = args.bank if args.bank and os.path.isfile(args.bank) else None
    provenance = {
        "suite": suite.name,
        "bank": {
            "name": bank.name,
            "file": bank_file,
            "sha256": sha256_file(bank_file) if bank_file else None,  # the file's bytes
            "content_sha256": bank.digest(),  # its wordings, base banks included (ParaphraseBank.digest)
        },
        "check_files": args.check,
    }
    bar = progress(total=cfg.steps, desc="adapt-text", unit="step", disable=args.no_progress)

    def on_step(loss: float) -> None:
        bar.update(1)
        bar.set_postfix(loss=f"{loss:.3f}")

    try:
        meta = adapt_text_encoder(
            source, bank, actions, cfg, args.out, check=check, on_step=on_step, force=args.force, provenance=provenance
        )
    except TextAdaptError as exc:
        raise CLIError(str(exc)) from None
    finally:
        bar.close()
    _print_adaptation(meta, args)
    return 0


def _print_adaptation(meta: dict, args: argparse.Namespace) -> None:
    loss = meta["loss"]
    print(
        f"adapted {args.encoder} on {meta['sentences']} sentences of {len(meta['actions'])} actions in "
        f"{meta['seconds']:.0f} s: loss {loss['first']:.3f} -> {loss['last_10_mean']:.3f} (mean of the last 10 steps)"
    )
    check = meta.get("check")
    if check:
        print(f"\n--check: the action named by the embedding alone ({check['sentences']} sentences)\n")
        print("| action | sentences | right before | right after |\n|---|---|---|---|")
        for action in dict.fromkeys(r["action"] for r in check["rows"]):
            rows = [r for r in check["rows"] if r["action"] == action]
            print(
                f"| {action} | {len(rows)} | {sum(r['right_before'] for r in rows)} | {sum(r['right_after'] for r in rows)} |"
            )
        print(f"| all | {check['sentences']} | {check['right_before']} | {check['right_after']} |")
        for r in check["rows"]:
            if not r["right_after"]:
                print(f"  still read as {r['after']!r}: {r['sentence']!r} ({r['action']})")
    if meta["settings"]["objective"] == "canonical":
        print(
            f"\nwrote {args.out}; read a run trained on {args.encoder} with features.text_normaliser={args.out} "
            "(in its config.yaml, or as an override when training it)"
        )
    else:
        print(f"\nwrote {args.out}; train with features.text_encoder={args.encoder} features.text_path={args.out}")
