#!/bin/bash
# 8e005fa's rays and bench (bins_h2.tar.xz) beside tray_racing's shader (tray_harness), the terrain
# first, then tray-cornell. `ib` is bvh_ib.wgsl: the single instance read from instances[0]
# instead of the uniform copy; `_off` adds --axis-copies off.
[ "${1:-tc}" != c ] && SCENES=terrain BINS=bins_h2.tar.xz RAYS=rays_head TAG=t TT=70 TF=50 RF=30 D=170 bash .bench_r/run7.sh tray:t1 rays:base:1 rays:ib:1 rays:ib:2 rays:base:2 tray:t2
[ "${1:-tc}" != t ] && SCENES=tray-cornell BINS=bins_h2.tar.xz RAYS=rays_head TAG=c D=75 bash .bench_r/run7.sh tray:1 rays:base:1 rays:acoff:1 rays:ib:1 rays:ib_off:1 bench:base:1 bench:acoff:1 tray:2 rays:ib_off:2 rays:ib:2 rays:acoff:2 rays:base:2 bench:acoff:2 bench:base:2 tray:3
