#!/usr/bin/env python3
"""Mitsuba 3's path-tracing throughput on its built-in Cornell box (`mi.cornell_box()`, the
`path` integrator with next-event estimation and MIS), the anchor that the Rust tracer's
`benches/bench.rs` is compared with on the same GPU.

    python tools/reference/cornell_throughput.py [--variant cuda_ad_rgb] [--size 1920x1080]
        [--spp 1,4,64] [--max-depth 8,9] [--runs 5] [--json out.json]

For each (max_depth, spp) it renders once untimed (JIT compilation, scene upload), then times
`--runs` renders with different seeds, each evaluated and synchronised, and reports the median.
Mitsuba's `max_depth` counts path segments: `max_depth = B + 1` is the Rust tracer's
`max_bounces = B` (camera ray plus B bounces), so depth 9 matches `bench --bounces 8`.
ms per spp is the median time divided by spp; Mpaths/s is pixels × spp / time.
"""

import argparse
import json
import statistics
import sys
import time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", default="cuda_ad_rgb")
    p.add_argument("--size", default="1920x1080")
    p.add_argument("--spp", default="1,4,64")
    p.add_argument("--max-depth", default="8,9")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--json")
    a = p.parse_args(argv)
    width, height = (int(v) for v in a.size.split("x"))

    import drjit as dr
    import mitsuba as mi

    mi.set_variant(a.variant)
    rows = []
    for depth in (int(v) for v in a.max_depth.split(",")):
        for spp in (int(v) for v in a.spp.split(",")):
            scene_dict = mi.cornell_box()
            scene_dict["integrator"]["max_depth"] = depth
            scene_dict["sensor"]["film"]["width"] = width
            scene_dict["sensor"]["film"]["height"] = height
            scene_dict["sensor"]["sampler"]["sample_count"] = spp
            scene = mi.load_dict(scene_dict)

            def once(seed):
                start = time.perf_counter()
                img = mi.render(scene, seed=seed, spp=spp)
                dr.eval(img)
                dr.sync_thread()
                return time.perf_counter() - start

            once(0)
            times = [once(1 + k) for k in range(a.runs)]
            t = statistics.median(times)
            rows.append({"max_depth": depth, "spp": spp, "width": width, "height": height,
                         "median_s": t, "times_s": times, "ms_per_spp": 1e3 * t / spp,
                         "mpaths_per_s": width * height * spp / t / 1e6})
            print(f"max_depth {depth}, {spp} spp: {1e3 * t:.2f} ms", file=sys.stderr)

    print(f"Mitsuba {mi.__version__} {a.variant}, built-in Cornell box, {width}x{height}")
    print("| max_depth | spp | median ms | ms per spp | Mpaths/s |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['max_depth']} | {r['spp']} | {1e3 * r['median_s']:.2f} | {r['ms_per_spp']:.2f} "
              f"| {r['mpaths_per_s']:.0f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"mitsuba": mi.__version__, "drjit": dr.__version__, "variant": a.variant,
                       "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
