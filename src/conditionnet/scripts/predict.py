"""`conditionnet predict --run RUN_DIR --image IMG --action TEXT [--action ...]`."""

from __future__ import annotations

import json

from conditionnet.scripts import (
    add_precision_argument,
    add_run_argument,
    add_text_normaliser_argument,
    add_threads_argument,
    apply_threads,
    load_predictor,
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "predict",
        help="condition probabilities of image(s) for action sentence(s)",
        description="Prints P(precondition), P(effect), P(unsatisfied) for every image x action.",
    )
    add_run_argument(p)
    p.add_argument("--image", action="append", required=True, help="image file (repeatable)")
    p.add_argument("--action", action="append", required=True, help="action sentence (repeatable)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_text_normaliser_argument(p)
    add_threads_argument(p)
    add_precision_argument(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np
    from PIL import Image

    from conditionnet.cli import CLIError

    images = []
    for path in args.image:
        try:
            images.append(np.asarray(Image.open(path).convert("RGB")))
        except (FileNotFoundError, OSError) as exc:
            raise CLIError(f"{path}: cannot read image ({exc})") from None
    apply_threads(args)
    predictor = load_predictor(args)
    probs = np.concatenate([predictor.predict(im, args.action) for im in images])  # sizes may differ
    classes = predictor.classes
    if args.json:
        print(
            json.dumps(
                [
                    {
                        "image": img,
                        "action": act,
                        **{c: float(probs[i, j, k]) for k, c in enumerate(classes)},
                        "predicted": classes[int(probs[i, j].argmax())],
                    }
                    for i, img in enumerate(args.image)
                    for j, act in enumerate(args.action)
                ],
                indent=2,
            )
        )
        return 0
    print(f"{'image':<28} {'action':<32} " + " ".join(f"{c:>12}" for c in classes) + "  predicted")
    for i, img in enumerate(args.image):
        for j, act in enumerate(args.action):
            row = " ".join(f"{probs[i, j, k]:12.3f}" for k in range(len(classes)))
            print(f"{img[-28:]:<28} {act[:32]:<32} {row}  {classes[int(probs[i, j].argmax())]}")
    return 0
