"""Per-step latency of the monitor's model: 1 camera frame x all task actions (6 for bartending).

    .venv/bin/python benchmarks/monitor.py [--run RUN_DIR] [--image-size 224] [--steps 60] [--warmup 5]

Paths over the same weights and the same frame (a 224x224 render of the sim scene when pybullet
is present, else random pixels), timed interleaved in one run:
- naive:   for each action, the backbone is re-run on the frame, then State + Condition Transformer,
           all in fp32 (what a per-(image, action) classifier would do);
- monitor: what `conditionnet monitor` runs per frame (`conditionnet.prediction.Predictor`): backbone
           and State Transformer once, the Condition Transformer once over all actions in one batch,
           text embeddings cached (computed before timing); once per precision (fp32, bf16). The one the
           precision policy picks on this CPU (`auto`) is marked; the speed-up is naive vs that one.
           bf16 where it is emulated (no AVX512-BF16/AMX) is timed on fewer steps: it is ~7x slower.
Without --run a randomly initialised ConditionNET (paper size) is used: latency does not depend on
the weights. The backbone's input side is the run's `features.image_size` (else --image-size, default
224 as in the paper; 168 gives a 12 x 12 patch grid and about half the work). Prints median and p95 per step in ms; the paper reports 21 +- 18 ms on an RTX A4000.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import numpy as np  # noqa: E402

TARGET_MS = 50.0


def _frame(seed: int = 0) -> tuple[np.ndarray, str]:
    try:
        from conditionnet.monitor.simworld import SimWorld, SimWorldConfig

        w = SimWorld(seed=seed, config=SimWorldConfig(image_size=(224, 224), renderer="tiny"))
        try:
            return w.render(), "sim render (front camera, 224x224)"
        finally:
            w.close()
    except Exception as exc:  # no pybullet: pixels do not change the cost
        rng = np.random.default_rng(seed)
        return rng.integers(0, 256, (224, 224, 3), dtype=np.uint8), f"random pixels ({type(exc).__name__})"


def _stats(ms: list[float]) -> dict:
    return {
        "median_ms": round(statistics.median(ms), 2),
        "p95_ms": round(float(np.percentile(ms, 95)), 2),
        "min_ms": round(min(ms), 2),
        "mean_ms": round(statistics.fmean(ms), 2),
        "std_ms": round(statistics.pstdev(ms), 2),
        "steps": len(ms),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--run", help="trained run dir or pretrained:NAME (e.g. pretrained:bartending); default: random init"
    )
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument(
        "--image-size",
        type=int,
        default=None,
        help="backbone input side without --run (default 224; a run uses its features.image_size)",
    )
    ap.add_argument("--threads", type=int, default=0, help="torch intra-op threads (default 0: one per physical core)")
    ap.add_argument(
        "--precisions",
        nargs="+",
        default=["fp32", "bf16"],
        choices=["fp32", "bf16"],
        help="monitor-path precisions to time (default both)",
    )
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    from conditionnet.hardware import configure_openmp

    configure_openmp()  # as the command line does, before torch loads
    import torch

    from conditionnet.encoders import load_image_encoder
    from conditionnet.encoders.image import ImageEncoder
    from conditionnet.hardware import configure_threads, cpu_info
    from conditionnet.monitor.runner import task_actions
    from conditionnet.precision import choose_precision
    from conditionnet.prediction import Predictor

    threads = configure_threads(args.threads)
    cpu = cpu_info()
    auto = choose_precision("auto", "cpu", cpu=cpu)
    actions = list(task_actions())
    if args.run:
        from conditionnet.runs import load_run

        run = load_run(args.run)
        size = run.config.features.image_size
        if args.image_size not in (None, size):
            ap.error(f"--image-size {args.image_size}: the run was trained on {size} px features")
        model, config, text_encoder = run.model, run.config, None
        model_desc = f"trained run {args.run}"
    else:
        from conditionnet.encoders.text import load_text_encoder
        from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig

        size = args.image_size or 224
        torch.manual_seed(0)
        model = ConditionNet(ConditionNetConfig(num_patches=(size // 14) ** 2)).eval()
        config, text_encoder = None, load_text_encoder("minilm")
        model_desc = (
            f"randomly initialised ConditionNET (paper size, {size} px input; no trained run given, latency "
            "does not depend on weights)"
        )
    enc_fp32 = load_image_encoder(dtype="fp32", image_size=size)
    preds = {}
    encoders = {
        p: enc_fp32 if p == "fp32" else ImageEncoder(enc_fp32.model, enc_fp32.source, dtype=p) for p in args.precisions
    }
    auto_name = f"monitor {auto.precision}"
    if "fp32" in encoders:
        # fp32's backbone runs on torch or onnxruntime (same tokens): time both; the Predictor's choice is
        # the one `fastest_exact_backbone` measured on this machine
        from conditionnet.encoders.int8 import build_onnx_encoder
        from conditionnet.encoders.runtime import fastest_exact_backbone

        picked = fastest_exact_backbone(enc_fp32)
        encoders["fp32 onnxruntime"] = (
            picked if picked is not enc_fp32 else build_onnx_encoder(enc_fp32, "fp32", threads=threads)
        )
        if auto.precision == "fp32" and picked is not enc_fp32:
            auto_name = "monitor fp32 onnxruntime"
    for p, enc in encoders.items():
        preds[p] = Predictor(model, config, text_encoder=text_encoder, image_encoder=enc, amp=p.split()[0])
        text_encoder = preds[p].text_encoder  # load it once
    text = next(iter(preds.values())).embed_actions(actions)  # cached once, as in the monitor
    image, image_desc = _frame()
    n_params = sum(p.numel() for p in model.parameters()) + sum(p.numel() for p in enc_fp32.model.parameters())

    @torch.inference_mode()
    def naive():
        out = []
        for i in range(len(actions)):
            tokens = enc_fp32.encode(image[None])  # backbone re-run for every action
            logits = model.predict_frames(tokens, text[i : i + 1])
            out.append(torch.softmax(logits.float(), -1))
        return torch.cat(out, dim=1)

    paths = {"naive fp32": naive}
    for p, pred in preds.items():
        paths[f"monitor {p}"] = lambda pred=pred: pred.predict(image[None], actions)
    # every so many rounds: the naive path (6 backbones) and emulated bf16 cost many monitor steps each
    every = {"naive fp32": 3, **{f"monitor {p}": 6 if p == "bf16" and not cpu.native_bf16 else 1 for p in preds}}
    reference = naive().numpy()
    diffs = {name: round(float(np.abs(reference - np.asarray(fn())).max()), 4) for name, fn in paths.items()}
    for _ in range(args.warmup):
        for name, fn in paths.items():
            if every[name] == 1:
                fn()
    # Interleaved so every path sees the same background load; CPU time per step as well: under contention wall
    # time includes waiting for a core, CPU time does not.
    wall = {n: [] for n in paths}
    cpu_ms = {n: [] for n in paths}
    load0 = os.getloadavg()[0]
    for i in range(args.steps):
        for name, fn in paths.items():
            if i % every[name]:
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name].append((time.perf_counter() - t0) * 1e3)
            cpu_ms[name].append((time.process_time() - c0) * 1e3)
    load1 = os.getloadavg()[0]
    chosen = auto_name if auto_name in paths else None
    res = {
        "machine": f"{cpu.describe()}; torch {torch.__version__}, {threads} thread(s), CPU only",
        "cpu": cpu.to_dict(),
        "policy": auto.to_dict(),
        "threads": threads,
        "load_average_1min": [round(load0, 2), round(load1, 2)],
        "model": model_desc,
        "image_size": size,
        "parameters_per_step": n_params,
        "frame": image_desc,
        "actions": len(actions),
        "paths": {n: _stats(v) for n, v in wall.items()},
        "cpu_time_per_step_ms": {n: _stats(v) for n, v in cpu_ms.items()},
        "max_abs_prob_diff_vs_naive": diffs,
        "auto_path": chosen,
        "target_median_ms": TARGET_MS,
        "paper": "21 +- 18 ms per step, 6 actions, RTX A4000 GPU",
    }
    if chosen:
        res["speedup_median"] = round(res["paths"]["naive fp32"]["median_ms"] / res["paths"][chosen]["median_ms"], 2)
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:  # torch's path: onnxruntime runs the same work out of its sight
        paths["monitor fp32" if "monitor fp32" in paths else chosen or "naive fp32"]()
    gflop = fc.get_total_flops() / 1e9
    res["monitor_gflop_per_step"] = round(gflop, 2)
    print(f"model: {model_desc}")
    print(f"machine: {res['machine']}")
    print(f"policy: auto -> {auto.precision} ({auto.reason}); 1-min load average {load0:.1f} -> {load1:.1f}")
    print(f"frame: {image_desc}; 1 frame x {len(actions)} actions per step")
    print(
        f"{'path':24s} {'median ms':>10s} {'p95 ms':>9s} {'min ms':>8s} {'CPU ms':>8s} {'steps':>6s} {'max |dp|':>9s}"
    )
    for name in paths:
        st, ct = res["paths"][name], res["cpu_time_per_step_ms"][name]
        mark = "  <- auto" if name == chosen else ""
        print(
            f"{name:24s} {st['median_ms']:10.1f} {st['p95_ms']:9.1f} {st['min_ms']:8.1f} {ct['median_ms']:8.1f} "
            f"{st['steps']:6d} {diffs[name]:9.4f}{mark}"
        )
    if chosen:
        med = res["paths"][chosen]["median_ms"]
        res["monitor_gflops_at_median"] = round(gflop / (med / 1e3), 1)
        res["meets_target"] = med <= TARGET_MS
        print(
            f"speed-up naive -> {chosen}: {res['speedup_median']}x; target median <= {TARGET_MS:.0f} ms: "
            f"{'met' if res['meets_target'] else 'NOT met'}"
        )
        print(
            f"{chosen}: {gflop:.1f} GFLOP per step in linear/conv layers (torch's FlopCounterMode; attention "
            f"kernels add ~10 % it does not count) -> {res['monitor_gflops_at_median']:.0f} GFLOP/s at the median"
        )
    print(f"paper: {res['paper']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
