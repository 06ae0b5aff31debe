"""Per-step latency of the monitor's model: 1 camera frame x all task actions (6 for bartending).

    .venv/bin/python benchmarks/monitor.py [--run RUN_DIR] [--image-size 224] [--steps 60] [--warmup 5]

Two paths over the same weights and the same frame (a 224x224 render of the sim scene when pybullet
is present, else random pixels):
- naive:   for each action, the backbone is re-run on the frame, then State + Condition Transformer,
           all in fp32 (what a per-(image, action) classifier would do);
- monitor: what `conditionnet monitor` runs per frame (`conditionnet.prediction.Predictor`): backbone
           and State Transformer once (bf16 autocast), the Condition Transformer once over all actions
           in one batch, text embeddings cached (computed before timing).
Without --run a randomly initialised ConditionNET (paper size) is used: latency does not depend on
the weights. The backbone's input side is the run's `features.image_size` (else --image-size, default
224 as in the paper; 168 gives a 12 x 12 patch grid and about half the work). Prints median and p95 per step in ms; the paper reports 21 +- 18 ms on an RTX A4000.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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
    return {"median_ms": round(statistics.median(ms), 2), "p95_ms": round(float(np.percentile(ms, 95)), 2),
            "min_ms": round(min(ms), 2),
            "mean_ms": round(statistics.fmean(ms), 2), "std_ms": round(statistics.pstdev(ms), 2), "steps": len(ms)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", help="trained run dir (model.safetensors + config.yaml); default: random init")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--image-size", type=int, default=None,
                    help="backbone input side without --run (default 224; a run uses its features.image_size)")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's choice)")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    import torch

    from conditionnet.encoders import load_image_encoder
    from conditionnet.encoders.image import ImageEncoder
    from conditionnet.monitor.scenarios import task_actions
    from conditionnet.prediction import Predictor

    if args.threads:
        torch.set_num_threads(args.threads)
    actions = list(task_actions())
    if args.run:
        from conditionnet.prediction import load_run

        run = load_run(args.run)
        size = run.config.features.image_size
        if args.image_size not in (None, size):
            ap.error(f"--image-size {args.image_size}: the run was trained on {size} px features")
    else:
        size = args.image_size or 224
    enc_bf16 = load_image_encoder(dtype="bf16", image_size=size)
    enc_fp32 = ImageEncoder(enc_bf16.model, enc_bf16.source, dtype="fp32")  # same weights, fp32 compute
    if args.run:
        pred = Predictor(run.model, run.config, image_encoder=enc_bf16, amp="bf16")
        model_desc = f"trained run {args.run}"
    else:
        from conditionnet.encoders.text import load_text_encoder
        from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig

        torch.manual_seed(0)
        model = ConditionNet(ConditionNetConfig(num_patches=(size // 14) ** 2)).eval()
        pred = Predictor(model, None, text_encoder=load_text_encoder("minilm"), image_encoder=enc_bf16, amp="bf16")
        model_desc = (f"randomly initialised ConditionNET (paper size, {size} px input; no trained run given, latency "
                      "does not depend on weights)")
    model = pred.model
    text = pred.embed_actions(actions)  # cached once, as in the monitor
    image, image_desc = _frame()
    n_params = sum(p.numel() for p in model.parameters()) + sum(p.numel() for p in enc_bf16.model.parameters())

    @torch.inference_mode()
    def naive():
        out = []
        for i in range(len(actions)):
            tokens = enc_fp32.encode(image[None])  # backbone re-run for every action
            logits = model.predict_frames(tokens, text[i : i + 1])
            out.append(torch.softmax(logits.float(), -1))
        return torch.cat(out, dim=1)

    def monitor_path():
        return pred.predict(image[None], actions)

    # same answers up to bf16 rounding: the two paths compute the same function
    diff = float(np.abs(naive().numpy() - monitor_path()).max())
    # Interleaved (3 monitor steps per naive step) so both paths see the same background load:
    # the 2 cores are shared with other jobs, and the load average is printed with the result.
    for _ in range(args.warmup):
        monitor_path()
    naive()
    # CPU time of this process per step as well: under contention wall time includes waiting for a core,
    # CPU time does not (with --threads 1 it is the single-core compute cost of a step).
    t_naive, t_mon, c_naive, c_mon = [], [], [], []
    load0 = os.getloadavg()[0]
    for i in range(args.steps):
        t0, c0 = time.perf_counter(), time.process_time()
        monitor_path()
        t_mon.append((time.perf_counter() - t0) * 1e3)
        c_mon.append((time.process_time() - c0) * 1e3)
        if i % 3 == 0:
            t0, c0 = time.perf_counter(), time.process_time()
            naive()
            t_naive.append((time.perf_counter() - t0) * 1e3)
            c_naive.append((time.process_time() - c0) * 1e3)
    load1 = os.getloadavg()[0]
    res = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
                   f"{torch.get_num_threads()} threads, CPU only",
        "load_average_1min": [round(load0, 2), round(load1, 2)],
        "model": model_desc, "image_size": size, "parameters_per_step": n_params, "frame": image_desc, "actions": len(actions),
        "naive_fp32_backbone_per_action": _stats(t_naive),
        "monitor_path_bf16_batched": _stats(t_mon),
        "cpu_time_per_step_ms": {"naive": _stats(c_naive), "monitor": _stats(c_mon)},
        "max_abs_prob_diff_naive_vs_monitor": round(diff, 4),
        "target_median_ms": TARGET_MS, "paper": "21 +- 18 ms per step, 6 actions, RTX A4000 GPU",
    }
    nv, mp = res["naive_fp32_backbone_per_action"], res["monitor_path_bf16_batched"]
    res["speedup_median"] = round(nv["median_ms"] / mp["median_ms"], 2)
    # The work per step, to tell a slow kernel from a CPU that is simply too small for the target.
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:
        monitor_path()
    gflop = fc.get_total_flops() / 1e9
    res["monitor_gflop_per_step"] = round(gflop, 2)
    res["monitor_gflops_at_median"] = round(gflop / (mp["median_ms"] / 1e3), 1)
    res["gflops_needed_for_target"] = round(gflop / (TARGET_MS / 1e3), 1)
    res["meets_target"] = mp["median_ms"] <= TARGET_MS
    print(f"model: {model_desc}")
    print(f"machine: {res['machine']}; 1-min load average {load0:.1f} -> {load1:.1f} (other jobs share the cores)")
    print(f"frame: {image_desc}; 1 frame x {len(actions)} actions per step")
    print(f"{'path':44s} {'median ms':>10s} {'p95 ms':>9s} {'min ms':>8s} {'steps':>6s}")
    print(f"{'naive (backbone per action, fp32)':44s} {nv['median_ms']:10.1f} {nv['p95_ms']:9.1f} {nv['min_ms']:8.1f} {nv['steps']:6d}")
    print(f"{'monitor (backbone once, bf16, batched)':44s} {mp['median_ms']:10.1f} {mp['p95_ms']:9.1f} {mp['min_ms']:8.1f} {mp['steps']:6d}")
    cn, cm = res["cpu_time_per_step_ms"]["naive"], res["cpu_time_per_step_ms"]["monitor"]
    print(f"{'CPU time per step (all threads), median':44s} naive {cn['median_ms']:.1f} ms, monitor {cm['median_ms']:.1f} ms")
    print(f"speed-up {res['speedup_median']}x; target median <= {TARGET_MS:.0f} ms: "
          f"{'met' if res['meets_target'] else 'NOT met'}; max |p_naive - p_monitor| = {diff:.4f}")
    print(f"monitor path work: {gflop:.1f} GFLOP per step in linear/conv layers (torch's FlopCounterMode; the "
          f"attention kernels add ~10 % it does not count) -> {res['monitor_gflops_at_median']:.0f} GFLOP/s at the "
          f"median; {TARGET_MS:.0f} ms needs >= {res['gflops_needed_for_target']:.0f} GFLOP/s")
    print(f"paper: {res['paper']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
