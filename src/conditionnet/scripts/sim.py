"""`conditionnet sim {generate,preview}`: simulated demonstrations of the bartending or tabletop suite (PyBullet,
headless)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser("sim", help="generate simulated robot demonstrations (PyBullet)")
    sub = parser.add_subparsers(dest="sim_command", metavar="ACTION", required=True)

    p = sub.add_parser(
        "generate",
        help="write single-action and whole-task episodes with successes and failures",
        description="Deterministic for a seed and resumable: re-running skips finished episodes.",
    )
    p.add_argument(
        "--suite",
        default="bartending",
        help="the simulated task suite: bartending (default) or tabletop (docs/simulation.md)",
    )
    p.add_argument(
        "--preset",
        choices=("paper", "quick"),
        help="paper: 544 single-action demonstrations + 60 whole-task episodes; quick: 36 single-action (tabletop: 40)",
    )
    p.add_argument("--episodes", type=int, help="single-action episodes (overrides the preset; 0: none)")
    p.add_argument(
        "--task-episodes",
        type=int,
        help="whole-task episodes (all the suite's actions), one failure injected in about half (overrides the preset)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes, or Ray actors with --executor ray (default 2)")
    p.add_argument(
        "--executor",
        choices=("pool", "ray"),
        default="pool",
        help="pool: processes of this machine; ray: Ray tasks, on a local Ray or the cluster at --address "
        "(the same episodes, byte for byte; docs/scaling.md)",
    )
    p.add_argument("--address", help="--executor ray: Ray cluster address (auto, HOST:PORT, ray://HOST:PORT)")
    p.add_argument("--out", required=True, help="dataset directory (created, or resumed)")
    p.add_argument("--success-rate", type=float, help="fraction of planned successes (default 406/544)")
    p.add_argument("--image-size", type=int, default=224, help="square frame size in pixels")
    p.add_argument("--fps", type=float, default=10.0, help="frames (control ticks) per second of sim time")
    p.add_argument("--cameras", default="front,side", help="comma-separated: front,side")
    p.add_argument(
        "--renderer",
        choices=("tiny", "egl", "auto"),
        default="tiny",
        help="tiny: TinyRenderer (no system packages, reproducible); egl: needs libEGL",
    )
    looks = p.add_argument_group(
        "looks (docs/simulation.md, 'Looks'): held-out looks to measure robustness, "
        "a random palette to train on; off by default"
    )
    looks.add_argument("--camera-offset", type=float, default=0.0, help="m each camera's eye moves, random direction")
    looks.add_argument("--fov", type=float, default=50.0, help="camera field of view in degrees (training: 50)")
    looks.add_argument(
        "--palette",
        choices=("train", "novel", "random"),
        default="train",
        help="novel: object and table colours unseen; random: any colour, drawn per episode (to train on)",
    )
    looks.add_argument(
        "--palette-share",
        type=float,
        default=1.0,
        help="share of episodes drawn with --palette, the rest with the training palette (default 1: all)",
    )
    looks.add_argument("--light", type=float, default=1.0, help="scale of ambient and diffuse light (training: 1.0)")
    looks.add_argument("--distractors", type=int, default=0, help="visual-only objects on the table (0-6)")
    p.add_argument("--no-preview", action="store_true", help="skip the contact sheet (preview.png)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_generate)

    p = sub.add_parser("preview", help="contact sheet PNG of a few episodes with phase and outcome labels")
    p.add_argument("dir", nargs="?", help="dataset directory (omit with --showcase)")
    p.add_argument("--out", help="PNG path (default DIR/preview.png, or showcase.png)")
    p.add_argument(
        "--showcase",
        action="store_true",
        help="simulate one nominal run and one episode per failure kind instead of reading DIR",
    )
    p.add_argument(
        "--suite", default="bartending", help="--showcase: the simulated suite whose task to show (or tabletop)"
    )
    p.add_argument("--seed", type=int, default=0, help="--showcase: scene seed")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--camera", help="camera name (default: the dataset's first)")
    p.set_defaults(func=_preview)


def _generate(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.sim.config import Looks, SceneConfig
    from conditionnet.sim.generate import config_from_preset, generate

    if args.preset is None and args.episodes is None and args.task_episodes is None:
        raise CLIError("sim generate: give --episodes N, --task-episodes N or --preset paper|quick")
    cameras = tuple(c.strip() for c in args.cameras.split(",") if c.strip())
    unknown = [c for c in cameras if c not in ("front", "side")]
    if unknown or not cameras:
        raise CLIError(f"sim generate --cameras: unknown camera(s) {unknown}; available: front, side")
    if args.image_size < 32:
        raise CLIError(f"sim generate --image-size: {args.image_size} is too small; use >= 32 (default 224)")
    try:
        looks = Looks(
            camera_offset=args.camera_offset,
            palette=args.palette,
            palette_share=args.palette_share,
            light=args.light,
            distractors=args.distractors,
        )
        scene = SceneConfig(
            image_size=(args.image_size, args.image_size),
            cameras=cameras,
            fps=args.fps,
            renderer=args.renderer,
            fov_deg=args.fov,
            looks=looks,
        )
        _ = scene.substeps
        cfg = config_from_preset(
            args.preset,
            out=Path(args.out),
            episodes=args.episodes,
            seed=args.seed,
            workers=args.workers,
            suite=args.suite,
            task_episodes=args.task_episodes,
            success_rate=args.success_rate,
            scene=scene,
            preview=not args.no_preview,
            progress=not args.no_progress,
            executor=args.executor,
            address=args.address,
        )
    except ValueError as exc:
        raise CLIError(f"sim generate: {exc}") from None
    from conditionnet.datasets.executors import RayUnavailableError

    try:
        report = generate(cfg)
    except (ValueError, RayUnavailableError) as exc:  # e.g. an existing dataset with other settings
        raise CLIError(str(exc)) from None
    except KeyboardInterrupt:
        import sys

        print(
            f"\ninterrupted: finished episodes are kept in {cfg.out}; re-run the same command to resume",
            file=sys.stderr,
        )
        return 130
    total = report.outcomes["success"] + report.outcomes["failure"]
    print(
        f"{cfg.out}: wrote {report.written} episode(s), skipped {report.skipped} already present, "
        f"{len(report.errors)} error(s), {report.seconds:.0f} s ({report.demos_per_minute:.1f} demos/min)"
    )
    if total:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(report.kinds.items(), key=lambda kv: -kv[1]))
        print(
            f"segments written: {report.outcomes['success']} success / {report.outcomes['failure']} failure ({kinds})"
        )
    if report.split:
        print(f"split: train {len(report.split['train'])}, val {len(report.split['val'])}")
    if report.preview:
        print(f"contact sheet: {report.preview}")
    for eid, tb in report.errors[:3]:
        print(f"error in {eid}:\n{tb}")
    return 1 if report.errors else 0


def _preview(args: argparse.Namespace) -> int:
    from conditionnet.cli import CLIError
    from conditionnet.sim.preview import contact_sheet

    if args.showcase:
        from conditionnet.sim.preview import showcase

        out = Path(args.out) if args.out else Path("showcase.png")
        try:
            path = showcase(out, seed=args.seed, camera=args.camera or "front", simulator=args.suite)
        except ValueError as exc:
            raise CLIError(f"sim preview --showcase: {exc}") from None
        print(f"wrote {path}")
        return 0
    if not args.dir:
        raise CLIError("sim preview: give a dataset directory, or --showcase")
    out = Path(args.out) if args.out else Path(args.dir) / "preview.png"
    try:
        path = contact_sheet(args.dir, out, episodes=args.episodes, camera=args.camera)
    except (ValueError, KeyError) as exc:
        raise CLIError(f"sim preview {args.dir}: {exc}") from None
    print(f"wrote {path}")
    return 0
