#!/bin/bash
# run9.sh, then the path tracer at 8e005fa (base) and at 984c998 (h984: rect lights), interleaved.
SCENES=terrain BINS=bins_h2.tar.xz RAYS=rays_head TAG=t TT=70 TF=50 RF=30 D=125 bash .bench_r/run7.sh tray:t1 rays:base:1 rays:ib:1 tray:t2 rays:base:2
SCENES=tray-cornell BINS=bins_h2.tar.xz RAYS=rays_head TAG=c D=35 bash .bench_r/run7.sh tray:1 rays:base:1 rays:acoff:1 rays:ib_off:1 rays:ib:1 tray:2 rays:base:2 rays:acoff:2
BINS=bins_h2.tar.xz TAG=b D=90 bash .bench_r/run7.sh bench:base:1 bench:h984:1 bench:base:2 bench:h984:2 bench:base:3 bench:h984:3
