#!/bin/bash
# run8.sh cut to what matters most, for a short call: the terrain (tray_racing, base, ib,
# tray_racing), then one round of tray-cornell.
SCENES=terrain BINS=bins_h2.tar.xz RAYS=rays_head TAG=t TT=70 TF=50 RF=30 D=125 bash .bench_r/run7.sh tray:t1 rays:base:1 rays:ib:1 tray:t2 rays:base:2
SCENES=tray-cornell BINS=bins_h2.tar.xz RAYS=rays_head TAG=c D=35 bash .bench_r/run7.sh tray:1 rays:base:1 rays:acoff:1 rays:ib_off:1 rays:ib:1 tray:2 rays:base:2 rays:acoff:2
