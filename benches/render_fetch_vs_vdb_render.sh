#!/bin/bash
# #16 (render part): whole-process `nimbus render data/scenes/bunny_vdb_render.toml` against the
# vdb_render command for the same settings (docs/BENCHMARKS.md), and against an older nimbus binary,
# interleaved in one loop, best of 5 (wall and user CPU, each its own best).
# Usage: OLD=/path/to/old/nimbus [STEP=voxels] [N=rounds] benches/render_fetch_vs_vdb_render.sh [WxH]
# STEP is the camera step in voxels on both sides (nimbus --step-voxels, vdb_render -step; default
# 1); the shadow step stays 3 voxels on both.
set -e
cd "$(dirname "$0")/.."
RES=${1:-640x480}
STEP=${STEP:-1}
N=${N:-5}
OLD=${OLD:-target/release/nimbus}
NEW=${NEW:-target/release/nimbus}
tmp=$(mktemp -d)
VR=(vdb_render data/bunny_fog.vdb "$tmp/v.exr" -res "$RES" -translate 0,5,30 -lookat 0,4.8,0 -fov 40 -absorb 0.1 -scatter 1.5 -light 0.3,0.3,0,0.7,0.7,0.7 -gain 0 -cutoff 1e-6 -step "$STEP" -shadowstep 3 -cpus 2)
# Wall and user seconds of one whole command.
t() { /usr/bin/time -f "%e %U" -o "$tmp/t" "$@" >/dev/null 2>&1; cat "$tmp/t"; }
min() { echo "if ($1 < $2) $1 else $2" | bc; }
bo=999; bn=999; bv=999; uo=999; un=999; uv=999
for _ in $(seq "$N"); do
  read -r w u < <(t "$OLD" render data/scenes/bunny_vdb_render.toml --res "$RES" --step-voxels "$STEP" -o "$tmp/o.exr"); bo=$(min "$w" $bo); uo=$(min "$u" $uo)
  read -r w u < <(t "$NEW" render data/scenes/bunny_vdb_render.toml --res "$RES" --step-voxels "$STEP" -o "$tmp/n.exr"); bn=$(min "$w" $bn); un=$(min "$u" $un)
  read -r w u < <(t "${VR[@]}"); bv=$(min "$w" $bv); uv=$(min "$u" $uv)
done
cmp -s "$tmp/o.exr" "$tmp/n.exr" && same=bit-identical || same=DIFFERENT
r() { echo "scale=2;$1/$2" | bc; }
echo "res $RES step $STEP best of $N | wall: old $bo s, new $bn s, vdb_render $bv s; old/new $(r $bo $bn), vdb_render/new $(r $bv $bn), vdb_render/old $(r $bv $bo) | user: old $uo s, new $un s, vdb_render $uv s; vdb_render/new $(r $uv $un), vdb_render/old $(r $uv $uo) | images $same | load $(cut -d' ' -f1-3 /proc/loadavg)"
rm -rf "$tmp"
