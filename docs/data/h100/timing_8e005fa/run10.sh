#!/bin/bash
# The terrain alone beside tray_racing, for a short call: tray_racing, base, ib, tray_racing.
SCENES=terrain BINS=bins_h2.tar.xz RAYS=rays_head TAG=t TT=70 TF=50 RF=30 D=120 bash .bench_r/run7.sh tray:t1 rays:base:1 rays:ib:1 tray:t2
