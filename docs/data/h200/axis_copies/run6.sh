#!/bin/bash
# Two run5.sh passes in one call: tray-cornell's variants, then the terrain.
SCENES=tray-cornell BINS=bins_ax3.tar.xz RAYS=rays_head D=60 bash .bench_r/run5.sh tray:1 rays:base:1 rays:ib:1 rays:ib_off:1 rays:z2_off:1 rays:ibz2_off:1 rays:new:1 rays:acoff:1 tray:2 rays:acoff:2 rays:new:2 rays:ibz2_off:2 rays:z2_off:2 rays:ib_off:2 rays:ib:2 rays:base:2 tray:3
SCENES=terrain BINS=bins_ax3.tar.xz RAYS=rays_head TAG=t D=100 bash .bench_r/run5.sh tray:t1 rays:base:1 rays:new:1 rays:ibz2_off:1 tray:t2 rays:base:2 rays:new:2
