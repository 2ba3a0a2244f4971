#!/bin/bash
# The SPIR-V modules of docs/data/h100/tray_port/call*/run.sh, from tray_port.wgsl: each variant's
# timed build and its counting build (COUNT_RAYS), composed and written by tools/pipeline_stats
# with the options wgpu-hal's Vulkan backend gives Bevy's trusted modules. Then the loop-control
# variants (loopctl.py) and spirv-opt's (SPIRV-Tools 2023.1). tray.spv and tray_count.spv, Slang's
# modules of tray_racing's own shader, come from the harness build in ../lean_traversal/README.md.
set -eu
OUT=${1:?usage: make_spv.sh OUT_DIR}
HERE=$(cd "$(dirname "$0")" && pwd)
PS=${PIPELINE_STATS:-tools/pipeline_stats/target/release/pipeline_stats}
mkdir -p "$OUT"
mk() {
  local tag=$1; shift
  local defs=(--def BLAS_STACK_SIZE=8 --def TLAS_STACK_SIZE=8)
  for d in "$@"; do defs+=(--def "$d"); done
  "$PS" dump --out "$OUT" --tag "${tag}_time" "${defs[@]}" --override tray_port="$HERE/tray_port.wgsl" tray_port
  "$PS" dump --out "$OUT" --tag "${tag}_count" "${defs[@]}" --def COUNT_RAYS --override tray_port="$HERE/tray_port.wgsl" tray_port
}
mk loop
mk unroll UNROLL
mk node OUR_NODE
mk stack OUR_STACK
mk shell OUR_SHELL
mk wt TRI_WT
mk inst OUR_INST
mk all OUR_NODE OUR_STACK OUR_SHELL
mk allwt OUR_NODE OUR_STACK OUR_SHELL TRI_WT
mk allinst OUR_NODE OUR_STACK OUR_SHELL TRI_WT OUR_INST
# call3 (prepared, not run): parts of our node test
mk npad OUR_NODE NO_PAD
mk nscale OUR_NODE NO_SCALE
mk ni2f OUR_NODE I2F_BYTES
mk nall OUR_NODE NO_PAD NO_SCALE I2F_BYTES
mk sn OUR_STACK OUR_NODE NO_PAD NO_SCALE
mk snwt OUR_STACK OUR_NODE NO_PAD NO_SCALE TRI_WT
mk nsel OUR_NODE NODE_SELECT
mk snsel OUR_STACK OUR_NODE NODE_SELECT
cd "$OUT"
for c in time count; do
  # Slang's loop controls: the node test's two loops Unroll, the traversal loop DontUnroll.
  python3 "$HERE/loopctl.py" main_loop_$c.spv main_ctl_$c.spv uudn
  python3 "$HERE/loopctl.py" main_loop_$c.spv main_dont_$c.spv nndn
  python3 "$HERE/loopctl.py" main_loop_$c.spv main_unr_$c.spv uunn
  spirv-opt -O main_loop_$c.spv -o main_opt_$c.spv
done
