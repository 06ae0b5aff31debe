"""`conditionnet serve --run RUN [--host 127.0.0.1] [--port 8000]`: the monitoring service over HTTP.

    conditionnet serve --run runs/full                 # http://127.0.0.1:8000/docs
    curl -s localhost:8000/healthz

Endpoints and message shapes: docs/monitoring.md ("Monitoring service"). Loopback by default: the service
has no authentication, so `--host 0.0.0.0` exposes the model to everyone who can reach the port.
"""

from __future__ import annotations

import logging

from conditionnet.scripts import (
    add_precision_argument,
    add_run_argument,
    add_text_normaliser_argument,
    add_threads_argument,
    apply_threads,
    load_predictor,
)

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "serve",
        help="HTTP monitoring service: condition probabilities and monitoring streams for a robot",
        description="Serves a trained run over HTTP (FastAPI + uvicorn): POST /v1/conditions, /v1/streams, "
        "/v1/streams/{id}/frames, GET /healthz, OpenAPI docs at /docs.",
    )
    add_run_argument(p)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0 picks a free one)")
    p.add_argument("--window", type=int, default=8, help="default consecutive mismatching frames for an anomaly")
    p.add_argument("--max-body-mb", type=float, default=8.0, help="largest request body in MiB (default 8)")
    p.add_argument("--max-pixels", type=int, default=4096 * 4096, help="largest image, width x height (default 16.7 M)")
    p.add_argument("--max-images", type=int, default=16, help="most images per /v1/conditions request (default 16)")
    p.add_argument("--max-streams", type=int, default=16, help="most open monitoring streams (default 16)")
    add_text_normaliser_argument(p)
    add_threads_argument(p)
    add_precision_argument(p)
    p.set_defaults(func=run)


def limits_from_args(args):
    from conditionnet.cli import CLIError
    from conditionnet.serve.limits import ServeLimits

    if not 0 <= args.port <= 65535:
        raise CLIError(f"--port must be in 0..65535, got {args.port}")
    try:
        return ServeLimits(
            max_body_bytes=int(args.max_body_mb * 1024 * 1024),
            max_pixels=args.max_pixels,
            max_images=args.max_images,
            max_streams=args.max_streams,
            window=args.window,
        )
    except ValueError as exc:  # names the limit; the options are its command-line spellings
        raise CLIError(f"{exc} (set --window, --max-body-mb, --max-pixels, --max-images, --max-streams > 0)") from None


def build_server(args):
    """The uvicorn server for `args`, the model loaded and warmed up (the first request pays nothing extra)."""
    import numpy as np
    import uvicorn

    from conditionnet.serve import create_app

    limits = limits_from_args(args)
    apply_threads(args)
    predictor = load_predictor(args)
    predictor.predict(np.zeros((1, 224, 224, 3), np.uint8), ["warm up"])  # loads both encoders now
    app = create_app(predictor, limits, name=str(args.run))
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        log.warning(
            "binding %s: the service has no authentication; anyone who can reach the port can use it", args.host
        )
    return uvicorn.Server(uvicorn.Config(app, host=args.host, port=args.port, log_level="info"))


def run(args) -> int:
    build_server(args).run()
    return 0
