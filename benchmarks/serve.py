"""Throughput and latency of the monitoring service (`conditionnet serve`) under 1 and 4 concurrent clients.

    .venv/bin/python benchmarks/serve.py [--run RUN_DIR] [--clients 1,4] [--requests 200] [--seconds 30]

The server runs in a child process (uvicorn on 127.0.0.1, a free port), the clients are threads of this
one, each with its own httpx connection. Per client count, two workloads, each bounded by `--requests`
requests in all and `--seconds` of wall time:
- `frames`: each client opens a stream and posts 224x224 PNG frames (`POST /v1/streams/{id}/frames`, the
  running action in its `pre` phase), one after the other;
- `conditions`: each client posts one 224x224 PNG for all task actions (`POST /v1/conditions`).
Printed per workload: requests/s, p50 and p95 latency (ms, as the client sees it) and the answers by status
(evaluated / dropped / 429). Without --run the model is a randomly initialised small ConditionNET behind the
weight-free test encoders (`conditionnet.testing`): the figures are then the service's own cost (HTTP,
JSON, base64, PNG decoding, the one-inference gate); with --run they include the run's backbone.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import multiprocessing as mp
import os
import statistics
import sys
import threading
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import numpy as np  # noqa: E402

TASK = [
    "pick up bottle",
    "pour juice into cup",
    "place bottle on table",
    "pick up cloth",
    "wipe table",
    "place cloth on table",
]


def _tiny_predictor():
    import torch

    from conditionnet.models.conditionnet import ConditionNet
    from conditionnet.prediction import Predictor
    from conditionnet.runs.config import load_config
    from conditionnet.testing import HashTextEncoder, PatchColorEncoder

    shape = ["model.width=64", "model.num_heads=4", "model.token_dim=32", "model.text_dim=32", "model.num_patches=16"]
    cfg = load_config(None, shape + ["model.head_hidden=32", "features.text_encoder=hash"])
    torch.manual_seed(0)
    return Predictor(ConditionNet(cfg.model), cfg, HashTextEncoder(32), PatchColorEncoder(32, grid=4), amp="fp32")


def _serve(run: str | None, threads: int, port_queue) -> None:
    """Child process: load the model, start uvicorn on a free port, report the port."""
    import uvicorn

    from conditionnet.hardware import configure_threads
    from conditionnet.serve import ServeLimits, create_app

    configure_threads(threads)
    if run:
        from conditionnet.prediction import Predictor
        from conditionnet.pretrained import resolve_run

        predictor = Predictor.from_run(resolve_run(run))
    else:
        predictor = _tiny_predictor()
    predictor.predict(np.zeros((1, 224, 224, 3), np.uint8), TASK)  # encoders loaded, text cached
    server = uvicorn.Server(uvicorn.Config(create_app(predictor, ServeLimits()), "127.0.0.1", 0, log_level="warning"))
    threading.Thread(target=lambda: _report_port(server, port_queue), daemon=True).start()
    server.run()


def _report_port(server, port_queue) -> None:
    while not server.started:
        time.sleep(0.02)
    port_queue.put(server.servers[0].sockets[0].getsockname()[1])


def _frame_png(seed: int = 0) -> str:
    from PIL import Image

    rng = np.random.default_rng(seed)
    img = np.full((224, 224, 3), 200, np.uint8)
    img[120:200, 90:130] = rng.integers(0, 256, 3)  # a "bottle" on a plain table
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def _client(url: str, workload: str, image: str, budget, deadline: float, out: list) -> None:
    import httpx

    with httpx.Client(base_url=url, timeout=60) as http:
        if workload == "frames":
            sid = http.post("/v1/streams", json={"actions": TASK}).json()["stream"]
            path, body = f"/v1/streams/{sid}/frames", {"image": image, "action": TASK[0], "phase": "pre"}
        else:
            path, body = "/v1/conditions", {"images": [image], "actions": TASK}
        while time.perf_counter() < deadline and budget.take():
            t0 = time.perf_counter()
            r = http.post(path, json=body)
            ms = (time.perf_counter() - t0) * 1e3
            status = r.json().get("status", "ok") if r.status_code == 200 else str(r.status_code)
            out.append((ms, status))


class _Budget:
    def __init__(self, n: int):
        self.n, self.lock = n, threading.Lock()

    def take(self) -> bool:
        with self.lock:
            self.n -= 1
            return self.n >= 0


def _measure(url: str, workload: str, clients: int, requests: int, seconds: float, image: str) -> dict:
    out: list = []
    budget, t0 = _Budget(requests), time.perf_counter()
    threads = [
        threading.Thread(target=_client, args=(url, workload, image, budget, t0 + seconds, out)) for _ in range(clients)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    ms = [m for m, _ in out]
    counts: dict[str, int] = {}
    for _, s in out:
        counts[s] = counts.get(s, 0) + 1
    return {
        "workload": workload,
        "clients": clients,
        "requests": len(out),
        "wall_s": round(wall, 2),
        "requests_per_s": round(len(out) / wall, 2) if wall > 0 else None,
        "p50_ms": round(statistics.median(ms), 1) if ms else None,
        "p95_ms": round(float(np.percentile(ms, 95)), 1) if ms else None,
        "answers": counts,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", help="trained run directory or pretrained:NAME (default: a small random-weight model)")
    ap.add_argument("--clients", default="1,4", help="concurrent client counts, comma-separated (default 1,4)")
    ap.add_argument("--requests", type=int, default=200, help="most requests per workload and client count")
    ap.add_argument("--seconds", type=float, default=30.0, help="most wall time per workload and client count")
    ap.add_argument("--threads", type=int, default=0, help="the server's torch threads (default 0: one per core)")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    clients = [int(c) for c in args.clients.split(",")]
    if args.requests < 1 or args.seconds <= 0 or min(clients) < 1:
        ap.error("--requests, --seconds and every --clients count must be positive")

    from conditionnet.hardware import cpu_info

    ctx = mp.get_context("spawn")
    ports = ctx.Queue()
    proc = ctx.Process(target=_serve, args=(args.run, args.threads, ports), daemon=True)
    proc.start()
    try:
        url = f"http://127.0.0.1:{ports.get(timeout=300)}"
        rows = _run_all(url, clients, args)
    finally:
        proc.terminate()
        proc.join(10)
    machine = f"{cpu_info().describe()}; load average {os.getloadavg()[0]:.2f} after the run"
    _print(rows, machine, args.run or "small random-weight ConditionNET, test encoders")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"machine": machine, "model": args.run or "tiny", "rows": rows}, fh, indent=2)
    return 0


def _run_all(url: str, clients: list[int], args) -> list[dict]:
    image = _frame_png()
    _measure(url, "conditions", 1, 5, 10, image)  # warm-up: first requests pay connection and kernel set-up
    rows = []
    for workload in ("frames", "conditions"):
        for n in clients:
            rows.append(_measure(url, workload, n, args.requests, args.seconds, image))
            print(json.dumps(rows[-1]), file=sys.stderr)
    return rows


def _print(rows: list[dict], machine: str, model: str) -> None:
    print(f"machine: {machine}")
    print(f"model:   {model}; one 224x224 PNG frame x {len(TASK)} actions per request")
    print(f"{'workload':<11} {'clients':>7} {'requests':>8} {'req/s':>8} {'p50 ms':>8} {'p95 ms':>8}  answers")
    for r in rows:
        answers = ", ".join(f"{k} {v}" for k, v in sorted(r["answers"].items()))
        print(
            f"{r['workload']:<11} {r['clients']:>7} {r['requests']:>8} {r['requests_per_s']:>8} "
            f"{r['p50_ms']:>8} {r['p95_ms']:>8}  {answers}"
        )


if __name__ == "__main__":
    sys.exit(main())
