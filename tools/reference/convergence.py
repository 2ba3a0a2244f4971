#!/usr/bin/env python3
"""Mitsuba's speed against error on a reference fixture's scene, for comparison with the Rust
tracer's convergence benchmark.

    python tools/reference/convergence.py [--variant llvm_ad_rgb] [--max-spp 1024]
        [--csv docs/data/mitsuba_cornell_box_64.csv] [--fixture tests/fixtures/reference/cornell_box_64.exr]

Rebuilds the fixture's scene with reference.py's own machinery (`build_scene`, from the command
line recorded in the fixture's JSON: same scene, camera, size, depth, background, ambient,
integrator), then renders it once per spp = 1, 2, 4, ..., --max-spp, each an independent render
with seed 1000 + log2(spp) (the fixtures use seeds 0..63), and times each `mi.render` call
(wall seconds, result evaluated; Python start-up, scene loading and the first kernel
compilation excluded by an untimed warm-up render at 1 spp with seed 999). For each render,
relMSE = mean over pixels and RGB channels of (I - R)^2 / (R^2 + 0.01) against the fixture.

Dr.Jit's kernel history tells whether a render compiled a kernel. Where it did (a new spp can
change the kernel), the same render (same seed, so the same image, which is checked) is run
again from the in-memory kernel cache: `seconds` in the CSV is that time, without JIT
compilation, and the time with it is printed and kept in the JSON beside the CSV. The on-disk
kernel cache is a fresh temporary directory unless --keep-jit-cache, so that "with JIT" means
compiled from scratch.

Writes the CSV (renderer,variant,scene,size,spp,seconds,relmse), a JSON of the same stem with
every detail, and prints a table and the time to relMSE 1e-2 and 1e-3 (log-log interpolation
between the first pair of renders that brackets the target; "not reached" otherwise).
"""

import argparse
import csv
import datetime
import json
import math
import os
import platform
import shlex
import shutil
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)

import reference  # noqa: E402  (reference.py in this folder)

TARGETS = (1e-2, 1e-3)
SEED_BASE = 1000
WARMUP_SEED = 999


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", default="llvm_ad_rgb", choices=["llvm_ad_rgb", "cuda_ad_rgb"])
    p.add_argument("--max-spp", type=int, default=1024, help="largest spp (rounded down to a power of two)")
    p.add_argument("--csv", default=os.path.join("docs", "data", "mitsuba_cornell_box_64.csv"))
    p.add_argument("--fixture", default=os.path.join("tests", "fixtures", "reference", "cornell_box_64.exr"),
                   help="reference EXR; its .json (same stem) says how it was rendered")
    p.add_argument("--keep-jit-cache", action="store_true",
                   help="use Dr.Jit's usual on-disk kernel cache (~/.drjit) instead of a fresh one")
    return p.parse_args(argv)


def fixture_render_args(meta, variant):
    """reference.py arguments that rebuild the fixture's scene: its recorded command line, less
    what concerns output and sample counts, with --variant replaced."""
    words = shlex.split(meta["command"])
    # "python tools/reference/reference.py ARGS..."
    i = next(k for k, w in enumerate(words) if w.endswith("reference.py"))
    words = words[i + 1:]
    drop_with_value = {"--out", "--spp", "--passes", "--seed", "--var-out", "--variant"}
    kept, k = [], 0
    while k < len(words):
        w = words[k]
        name = w.split("=", 1)[0]
        if name in drop_with_value:
            k += 1 if "=" in w else 2
            continue
        kept.append(w)
        k += 1
    args = reference.build_parser().parse_args(kept + ["--out", os.devnull, "--spp", "1", "--variant", variant])
    # The JSON records the scene path relative to the directory the fixture was made in (the
    # repository root).
    if not os.path.isabs(args.scene):
        args.scene = os.path.normpath(os.path.join(REPO, args.scene))
    return args


def check_against_fixture(built, args, meta):
    """The rebuilt scene must be the fixture's: size, depth, background, ambient, camera."""
    import numpy as np

    problems = []
    if [built.width, built.height] != list(meta["size"]):
        problems.append(f"size {built.width}x{built.height} vs {meta['size']}")
    if args.max_bounces != meta["max_bounces"]:
        problems.append(f"max_bounces {args.max_bounces} vs {meta['max_bounces']}")
    for key in ("background", "ambient"):
        if not np.allclose(getattr(args, key), meta[key]):
            problems.append(f"{key} {getattr(args, key)} vs {meta[key]}")
    if args.integrator != meta.get("integrator", "reference"):
        problems.append(f"integrator {args.integrator} vs {meta['integrator']}")
    cam = meta["camera"]
    if not np.allclose(built.cam.world, np.array(cam["world_from_camera"]), rtol=1e-6, atol=1e-4):
        problems.append("camera matrix differs")
    if not math.isclose(built.cam.yfov, cam["yfov_radians"], rel_tol=1e-6):
        problems.append(f"yfov {built.cam.yfov} vs {cam['yfov_radians']}")
    if not math.isclose(built.near_clip, cam["near_clip"], rel_tol=1e-5):
        problems.append(f"near clip {built.near_clip} vs {cam['near_clip']}")
    if problems:
        sys.exit("error: the rebuilt scene is not the fixture's: " + "; ".join(problems))


def interpolate_time(rows, target, key):
    """Seconds at which relMSE first falls to `target`, log-log interpolated between the two
    renders that bracket it; a string where it cannot be."""
    if rows[0]["relmse"] <= target:
        return f"<= {rows[0][key]:.3g} s (already at {rows[0]['spp']} spp)"
    for a, b in zip(rows, rows[1:]):
        if a["relmse"] > target >= b["relmse"]:
            f = (math.log(target) - math.log(a["relmse"])) / (math.log(b["relmse"]) - math.log(a["relmse"]))
            t = math.exp(math.log(a[key]) + f * (math.log(b[key]) - math.log(a[key])))
            spp = math.exp(math.log(a["spp"]) + f * (math.log(b["spp"]) - math.log(a["spp"])))
            return t, spp
    return f"not reached (lowest relMSE {min(r['relmse'] for r in rows):.3g} by {rows[-1]['spp']} spp)"


def nice_path(path):
    rel = os.path.relpath(path, os.getcwd())
    return path if rel.startswith("..") else rel


def fmt_time_to(v):
    return v if isinstance(v, str) else f"{v[0]:.3g} s (~{v[1]:.0f} spp)"


def main(argv=None):
    opts = parse_args(sys.argv[1:] if argv is None else argv)
    if opts.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ \
            and os.path.exists(reference.DEFAULT_LLVM):
        os.environ["DRJIT_LIBLLVM_PATH"] = reference.DEFAULT_LLVM
    cache_dir = None
    if not opts.keep_jit_cache:
        cache_dir = tempfile.mkdtemp(prefix="drjit_cache_")
        os.environ["DRJIT_CACHE_DIR"] = cache_dir  # read when Dr.Jit initialises (first import)

    fixture = os.path.abspath(opts.fixture)
    with open(os.path.splitext(fixture)[0] + ".json") as f:
        meta = json.load(f)
    args = fixture_render_args(meta, opts.variant)

    import numpy as np
    import drjit as dr
    import mitsuba as mi

    t0 = time.perf_counter()
    built = reference.build_scene(args)  # sets the variant
    t_build = time.perf_counter() - t0
    check_against_fixture(built, args, meta)
    ref = np.array(mi.Bitmap(fixture), dtype=np.float64)[:, :, :3]
    var_path = os.path.splitext(fixture)[0] + "_var.exr"
    ref_var = np.array(mi.Bitmap(var_path), dtype=np.float64)[:, :, :3] if os.path.exists(var_path) else None
    if ref.shape != (built.height, built.width, 3):
        sys.exit(f"error: fixture is {ref.shape}, scene renders {built.height}x{built.width}")
    denom = ref * ref + 0.01
    # The fixture's own noise: what the relMSE of a perfect image against it would be.
    floor = float(np.mean(ref_var / denom)) if ref_var is not None else None

    scene = built.scene
    width, height = built.width, built.height

    def render(seed, spp):
        dr.kernel_history_clear()
        start = time.perf_counter()
        img = mi.render(scene, seed=seed, spp=spp)
        dr.eval(img)
        dr.sync_thread()
        out = np.array(img, dtype=np.float64)[:, :, :3]
        seconds = time.perf_counter() - start
        hist = [h for h in dr.kernel_history() if h.get("type") == dr.KernelType.JIT]
        compiled = [h for h in hist if not h.get("cache_hit", False)]
        info = {
            "kernels": len(hist),
            "compiled": len(compiled),
            "compiled_from_scratch": sum(1 for h in compiled if not h.get("cache_disk", False)),
            "codegen_ms": round(sum(h.get("codegen_time", 0.0) for h in hist), 2),
            "backend_ms": round(sum(h.get("backend_time", 0.0) for h in hist), 2),
            "execution_ms": round(sum(h.get("execution_time", 0.0) for h in hist), 2),
            "hashes": sorted({str(h.get("hash")) for h in hist}),
        }
        return out, seconds, info

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    _, warm_seconds, warm_info = render(WARMUP_SEED, 1)
    print(f"warm-up (1 spp, seed {WARMUP_SEED}, untimed in the results): {warm_seconds:.2f} s, "
          f"{warm_info['compiled']} kernel(s) compiled, backend {warm_info['backend_ms']:.0f} ms", file=sys.stderr)

    rows = []
    n_max = int(math.log2(max(1, opts.max_spp)))
    for e in range(n_max + 1):
        spp = 1 << e
        seed = SEED_BASE + e
        img, first_seconds, first_info = render(seed, spp)
        row = {"spp": spp, "seed": seed, "seconds_first_call": first_seconds, "first_call": first_info,
               "recompiled": first_info["compiled"] > 0}
        if row["recompiled"]:
            again, seconds, info = render(seed, spp)
            row["rerun_identical"] = bool(np.array_equal(again, img))
            if not row["rerun_identical"]:
                print(f"warning: rerendering {spp} spp with seed {seed} gave a different image", file=sys.stderr)
            row["rerun"] = info
        else:
            seconds = first_seconds
        row["seconds"] = seconds  # without JIT compilation
        row["seconds_with_jit"] = first_seconds
        nonfinite = int(np.count_nonzero(~np.isfinite(img)))
        if nonfinite:
            print(f"warning: {nonfinite} non-finite values at {spp} spp", file=sys.stderr)
        row["relmse"] = float(np.mean((img - ref) ** 2 / denom))
        row["mean_rgb"] = img.reshape(-1, 3).mean(axis=0).tolist()
        rows.append(row)
        print(f"{spp:5d} spp: {seconds:7.3f} s (first call {first_seconds:7.3f} s, "
              f"{first_info['compiled']} compiled), relMSE {row['relmse']:.4e}", file=sys.stderr)

    # Least-squares log-log slope of relMSE against spp (1/spp for an unbiased renderer, until
    # the fixture's noise floor).
    x = np.log([r["spp"] for r in rows])
    y = np.log([r["relmse"] for r in rows])
    slope = float(np.polyfit(x, y, 1)[0]) if len(rows) >= 2 else float("nan")

    renderer = f"mitsuba-{mi.__version__}"
    scene_name = os.path.basename(args.scene)
    size = f"{width}x{height}"
    csv_path = os.path.abspath(opts.csv)
    os.makedirs(os.path.dirname(csv_path), exist_ok=True)
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["renderer", "variant", "scene", "size", "spp", "seconds", "relmse"])
        for r in rows:
            w.writerow([renderer, opts.variant, scene_name, size, r["spp"], f"{r['seconds']:.6f}", f"{r['relmse']:.6e}"])

    any_recompiled = any(r["recompiled"] for r in rows)
    time_to = {}
    for target in TARGETS:
        time_to[f"{target:g}"] = {
            "without_jit": interpolate_time(rows, target, "seconds"),
            "with_jit": interpolate_time(rows, target, "seconds_with_jit"),
        }

    try:
        load = os.getloadavg()
    except OSError:
        load = None
    details = {
        "command": "python tools/reference/convergence.py " + " ".join(shlex.quote(a) for a in
                                                                      (sys.argv[1:] if argv is None else argv)),
        "csv": nice_path(csv_path),
        "fixture": os.path.relpath(fixture, os.getcwd()),
        "fixture_command": meta["command"],
        "scene": os.path.relpath(args.scene, os.getcwd()),
        "renderer": renderer,
        "drjit_version": dr.__version__,
        "variant": opts.variant,
        "size": [width, height],
        "max_bounces": args.max_bounces,
        "seeds": f"{SEED_BASE} + log2(spp); warm-up seed {WARMUP_SEED} at 1 spp",
        "relmse": "mean over pixels and RGB channels of (I - R)^2 / (R^2 + 0.01)",
        "relmse_floor_from_fixture_variance": floor,
        "loglog_slope": slope,
        "seconds": "wall time of mi.render plus evaluation and copy to numpy; 'seconds' excludes JIT "
                   "compilation (a rerun from the in-memory kernel cache where the first call compiled)",
        "jit_recompiled_per_spp": any_recompiled,
        "jit_cache": "fresh temporary directory" if cache_dir else "~/.drjit (kept)",
        "scene_build_seconds": round(t_build, 3),
        "warmup": {"seconds": warm_seconds, **warm_info},
        "machine": {"cpus": os.cpu_count(), "drjit_threads": dr.thread_count(), "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine(),
                    "load_average_at_end": list(load) if load else None},
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "time_to_relmse": time_to,
        "rows": rows,
    }
    with open(os.path.splitext(csv_path)[0] + ".json", "w") as f:
        json.dump(details, f, indent=2, default=lambda o: str(o))
        f.write("\n")
    if cache_dir:
        shutil.rmtree(cache_dir, ignore_errors=True)

    print(f"\n{renderer} {opts.variant}, {scene_name} {size}, max_bounces {args.max_bounces}, "
          f"{dr.thread_count()} threads on {os.cpu_count()} CPUs")
    print(f"{'spp':>5} {'seconds':>9}" + (f" {'with JIT':>9} {'compiled':>8}" if any_recompiled else "")
          + f" {'relMSE':>11}")
    for r in rows:
        print(f"{r['spp']:>5} {r['seconds']:>9.3f}"
              + (f" {r['seconds_with_jit']:>9.3f} {r['first_call']['compiled']:>8}" if any_recompiled else "")
              + f" {r['relmse']:>11.4e}")
    print(f"log-log slope of relMSE against spp: {slope:.3f}"
          + (f"; the fixture's own noise adds {floor:.2e} to every relMSE" if floor is not None else ""))
    print("JIT: " + ("Dr.Jit compiled a new kernel at some spp; 'seconds' is the rerun from the kernel cache, "
                     "'with JIT' the first call" if any_recompiled else
                     "no render after the warm-up compiled a kernel (spp and seed do not change it), so "
                     "'seconds' is with and without JIT alike")
          + f"; the warm-up's one-off compilation: {warm_info['compiled']} kernel(s), codegen "
            f"{warm_info['codegen_ms']:.0f} ms + LLVM {warm_info['backend_ms']:.0f} ms, warm-up call "
            f"{warm_seconds:.2f} s in all")
    for target in TARGETS:
        t = time_to[f"{target:g}"]
        print(f"time to relMSE {target:g}: {fmt_time_to(t['without_jit'])}"
              + (f"; with JIT {fmt_time_to(t['with_jit'])}" if any_recompiled else ""))
    print(f"wrote {details['csv']} and {os.path.splitext(details['csv'])[0]}.json")


if __name__ == "__main__":
    main()
