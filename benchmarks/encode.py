"""Speed of every image-encoder path on this CPU, and how far each path's tokens are from fp32.

    .venv/bin/python benchmarks/encode.py                                  # 224 px, batch 1 and 8, every path
    .venv/bin/python benchmarks/encode.py --image-size 168 224 --paths fp32 int8 --threads 2 --json out.json

Paths (all time `forward_preprocessed`, the backbone only, after a warm-up; the median of repeated calls):
  fp32      torch, float32: the reference every error is measured against
  bf16      torch under bf16 autocast; "emulated" where the CPU has no bf16 units (timed briefly, it is slow)
  ort-fp32  onnxruntime running the fp32 ONNX export of the same backbone
  int8      onnxruntime running the static QDQ int8 model, calibrated on simulator frames (built once, cached
            under $CONDITIONNET_CACHE/onnx/)

Accuracy: relative L2 ||t - t_fp32|| / ||t_fp32|| over all tokens, and the per-token cosine, on held-out
simulator frames (other scenes than the calibration frames). The path the precision policy's ``auto`` picks
is marked; ``auto`` never picks int8. int8 is worth adopting only where its tokens stay within 2 % relative
L2 of fp32, validation F1 drops by at most 0.005 (not measured here) and it is faster than auto's path.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from conditionnet.hardware import configure_openmp  # torch-free

configure_openmp()  # before torch loads OpenMP: idle threads sleep instead of spinning

PATHS = ("fp32", "bf16", "ort-fp32", "int8")
#: Scenes of the held-out frames start here; calibration scenes start at 0 (a few dozen frames, a few scenes).
HELDOUT_SEED = 1000
INT8_MAX_REL_L2 = 0.02


def _time(fn, seconds: float, min_iters: int) -> list[float]:
    times = []
    start = time.perf_counter()
    while len(times) < min_iters or time.perf_counter() - start < seconds:
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return times


def _batch(frames, n):
    """``n`` frames, repeating the held-out ones if there are fewer."""
    return [frames[i % len(frames)] for i in range(n)]


def sim_calibration(num_frames: int = 32, seed: int = 0, cache_root: Path | None = None):
    """`sim_frames`, rendered once and kept under the cache, so a cached int8 model is found without rendering."""
    import numpy as np

    from conditionnet.encoders.int8 import CalibrationSet
    from conditionnet.encoders.onnx_import import cache_dir
    from conditionnet.fileio import atomic_path
    from conditionnet.sim.frames import sim_frames

    path = (cache_root or cache_dir()) / "calibration" / f"sim-seed{seed}-n{num_frames}-v1.npy"
    if path.exists():
        try:
            frames = list(np.load(path, allow_pickle=False))
            return CalibrationSet(frames, f"sim:seed={seed},frames={num_frames}")
        except (OSError, ValueError) as e:
            print(f"calibration frames {path} are unreadable ({e}); rendering them again")
    print(f"rendering {num_frames} simulator frames for int8 calibration (seed {seed}), once, into {path}")
    frames = sim_frames(num_frames, seed)
    with atomic_path(path, suffix=".npy") as tmp:
        np.save(tmp, np.stack(frames), allow_pickle=False)
    return CalibrationSet(frames, f"sim:seed={seed},frames={num_frames}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--image-size", type=int, nargs="+", default=[224], help="backbone input side(s), px")
    ap.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--paths", nargs="+", default=list(PATHS), choices=PATHS)
    ap.add_argument(
        "--threads",
        type=int,
        default=0,
        help="intra-op threads for torch and onnxruntime (0: one per physical core, conditionnet.hardware)",
    )
    ap.add_argument("--seconds", type=float, default=3.0, help="timed seconds per path and batch size")
    ap.add_argument("--heldout-frames", type=int, default=8, help="simulator frames the errors are measured on")
    ap.add_argument("--calibration", default="sim", help="int8 calibration frames: 'sim' (rendered) or a dataset dir")
    ap.add_argument("--calibration-frames", type=int, default=32)
    ap.add_argument(
        "--int8-weights",
        choices=["auto", "s8", "u8"],
        default="auto",
        help="auto: s8 where the CPU has VNNI/AMX-INT8, else u8 (no AVX2 saturation)",
    )
    ap.add_argument("--int8-fp32-blocks", type=int, nargs="*", default=[], help="blocks kept float in the int8 model")
    ap.add_argument("--weights", default=None, help="explicit weights (default: the documented source order)")
    ap.add_argument("--json", default=None, help="also write every figure to this JSON file")
    args = ap.parse_args(argv)

    import torch

    from conditionnet.encoders import ImageEncoder, load_image_encoder
    from conditionnet.hardware import configure_threads, cpu_info
    from conditionnet.precision import choose_precision

    threads = configure_threads(args.threads)
    cpu = cpu_info()
    auto = choose_precision("auto")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    header = {
        "cpu": cpu.describe(),
        "torch": torch.__version__,
        "threads": threads,
        "auto": auto.precision,
        "auto_reason": auto.reason,
        "load_average": [round(x, 2) for x in load],
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
    }
    print(f"CPU: {header['cpu']}")
    print(f"torch {torch.__version__}, {threads} thread(s), OMP_WAIT_POLICY={header['omp_wait_policy']}")
    print(f"precision policy: auto -> {auto.precision} ({auto.reason}); auto never picks int8")
    print(
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} logical CPUs "
        "(figures compare only on an equally loaded machine)"
    )

    wants_ort = any(p in args.paths for p in ("ort-fp32", "int8"))
    if wants_ort:
        import onnxruntime

        from conditionnet.encoders import int8 as int8_mod

        print(f"onnxruntime {onnxruntime.__version__}")
        header["onnxruntime"] = onnxruntime.__version__
    from conditionnet.encoders.int8 import token_agreement
    from conditionnet.sim.frames import sim_frames

    t0 = time.perf_counter()
    held_out = sim_frames(args.heldout_frames, seed=HELDOUT_SEED)
    print(
        f"held-out frames: {len(held_out)} simulator frames from scenes {HELDOUT_SEED}+ "
        f"({time.perf_counter() - t0:.0f} s to render)"
    )

    calibration = recipe = None
    if "int8" in args.paths:
        if args.calibration == "sim":
            calibration = sim_calibration(args.calibration_frames)
        else:
            calibration = int8_mod.dataset_calibration(args.calibration, args.calibration_frames)
        recipe = int8_mod.default_recipe(cpu)
        if args.int8_weights != "auto":
            recipe = int8_mod.QuantRecipe(weights=args.int8_weights)
        if args.int8_fp32_blocks:
            from dataclasses import replace

            recipe = replace(recipe, fp32_blocks=tuple(args.int8_fp32_blocks))
        print(
            f"int8: calibration {calibration.source} ({len(calibration)} frames, sha256 {calibration.digest[:12]}), "
            f"recipe {recipe.to_dict()}"
        )

    rows = []
    for size in args.image_size:
        base = load_image_encoder(weights=args.weights, dtype="fp32", image_size=size)
        if size == args.image_size[0]:
            print(f"encoder: {base.name} from {base.source}")
            t = statistics.median(_time(lambda b=base: b.preprocess(_batch(held_out, 8)), 1.0, 3))
            print(f"preprocess: {1000 * t / 8:.1f} ms/frame ({held_out[0].shape[1]}x{held_out[0].shape[0]} -> {size})")
        reference = base.encode(held_out, batch_size=8)
        encoders, info = {}, {}
        for path in args.paths:
            t_build = time.perf_counter()
            note = []
            if path == "fp32":
                enc = base
            elif path == "bf16":
                enc = ImageEncoder(base.model, base.source, dtype="bf16")
                if not cpu.native_bf16:
                    note.append("emulated")
            elif path == "ort-fp32":
                enc = int8_mod.build_onnx_encoder(base, "fp32", threads=threads)
            else:
                enc = int8_mod.build_onnx_encoder(base, "int8", calibration, recipe, threads=threads)
            if path == auto.precision:
                note.append("auto")
            encoders[path] = enc
            info[path] = {"note": ", ".join(note), "build_s": round(time.perf_counter() - t_build, 2)}
            if path != "fp32":
                info[path].update(token_agreement(enc.encode(held_out, batch_size=8), reference))
        # emulated bf16 is ~7x slower than fp32: a couple of calls are enough to show it
        slow = {p for p in encoders if p == "bf16" and not cpu.native_bf16}
        for bs in args.batch_sizes:
            inputs = {p: e.preprocess(_batch(held_out, bs)) for p, e in encoders.items()}
            for p, e in encoders.items():
                e.forward_preprocessed(inputs[p])  # warm-up: kernel selection, bf16 casts, onnxruntime arenas
            # Rounds that run every path once each: on a shared machine the load drifts, and interleaving
            # gives each path the same share of it instead of whatever load its own time slot had.
            times = {p: [] for p in encoders}
            fast = [p for p in encoders if p not in slow]
            while True:
                for p, e in encoders.items():
                    if p in slow and len(times[p]) >= 2:
                        continue
                    t = time.perf_counter()
                    e.forward_preprocessed(inputs[p])
                    times[p].append(time.perf_counter() - t)
                # the budget counts the fast paths' own time, so a slow emulated call does not eat their share
                spent = sum(sum(times[p]) for p in fast)
                if not fast or (all(len(times[p]) >= 3 for p in fast) and spent >= args.seconds * len(fast)):
                    break
            for p in encoders:
                med = statistics.median(times[p])
                rows.append(
                    {
                        "image_size": size,
                        "path": p,
                        "batch": bs,
                        "ms_per_frame": 1000 * med / bs,
                        "frames_per_s": bs / med,
                        "calls": len(times[p]),
                        **info[p],
                    }
                )
                r = rows[-1]
                err = (
                    f"{r['rel_l2']:>8.4f} {r['cos_mean']:>8.5f} {r['cos_min']:>8.5f}"
                    if "rel_l2" in r
                    else f"{'(ref)':>8} {'':>8} {'':>8}"
                )
                if len(rows) == 1:
                    print(
                        f"{'px':>4} {'path':>8} {'batch':>5} {'ms/frame':>9} {'frames/s':>9} {'calls':>5} "
                        f"{'rel L2':>8} {'cos':>8} {'cos min':>8}  note"
                    )
                print(
                    f"{size:>4} {p:>8} {bs:>5} {r['ms_per_frame']:>9.1f} {r['frames_per_s']:>9.2f} "
                    f"{r['calls']:>5} {err}  {r['note']}",
                    flush=True,
                )

    # the adoption rule for int8, as far as a benchmark can judge it
    verdicts = []
    for size in args.image_size:
        i8 = {r["batch"]: r for r in rows if r["image_size"] == size and r["path"] == "int8"}
        ref = {r["batch"]: r for r in rows if r["image_size"] == size and r["path"] == auto.precision}
        if not i8 or not ref:
            continue
        rel = next(iter(i8.values()))["rel_l2"]
        speed = {bs: ref[bs]["ms_per_frame"] / i8[bs]["ms_per_frame"] for bs in i8 if bs in ref}
        ok_err, ok_speed = rel <= INT8_MAX_REL_L2, all(s > 1.0 for s in speed.values())
        verdict = {
            "image_size": size,
            "rel_l2": rel,
            "speedup_vs_auto": speed,
            "within_error": ok_err,
            "faster": ok_speed,
            "adopt": False,
        }
        verdicts.append(verdict)
        speeds = ", ".join(f"batch {bs}: {s:.2f}x" for bs, s in speed.items())
        print(
            f"int8 at {size} px: rel L2 {rel:.4f} ({'within' if ok_err else 'over'} the {INT8_MAX_REL_L2:.0%} "
            f"limit), speed vs auto's {auto.precision}: {speeds} -> "
            + (
                "passes the error and speed gates; validation F1 must still be checked before adopting it"
                if ok_err and ok_speed
                else "stays off"
            )
        )
    if args.json:
        from conditionnet.fileio import write_json_atomic

        write_json_atomic(args.json, {**header, "rows": rows, "int8": verdicts})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
