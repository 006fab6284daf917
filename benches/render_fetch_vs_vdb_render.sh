#!/bin/bash
# #16 (render part): whole-process `nimbus render data/scenes/bunny_vdb_render.toml` against the
# vdb_render command for the same settings (docs/BENCHMARKS.md), and against an older nimbus binary,
# interleaved in one loop, best of 5. Usage: OLD=/path/to/old/nimbus benches/render_fetch_vs_vdb_render.sh [WxH]
set -e
cd "$(dirname "$0")/.."
RES=${1:-640x480}
OLD=${OLD:-target/release/nimbus}
NEW=${NEW:-target/release/nimbus}
tmp=$(mktemp -d)
VR=(vdb_render data/bunny_fog.vdb "$tmp/v.exr" -res "$RES" -translate 0,5,30 -lookat 0,4.8,0 -fov 40 -absorb 0.1 -scatter 1.5 -light 0.3,0.3,0,0.7,0.7,0.7 -gain 0 -cutoff 1e-6 -cpus 2)
t() { local s; s=$(date +%s.%N); "$@" >/dev/null 2>&1; echo "$(date +%s.%N) - $s" | bc; }
min() { echo "if ($1 < $2) $1 else $2" | bc; }
bo=999; bn=999; bv=999
for _ in 1 2 3 4 5; do
  bo=$(min "$(t "$OLD" render data/scenes/bunny_vdb_render.toml --res "$RES" -o "$tmp/o.exr")" $bo)
  bn=$(min "$(t "$NEW" render data/scenes/bunny_vdb_render.toml --res "$RES" -o "$tmp/n.exr")" $bn)
  bv=$(min "$(t "${VR[@]}")" $bv)
done
cmp -s "$tmp/o.exr" "$tmp/n.exr" && same=bit-identical || same=DIFFERENT
echo "res $RES best of 5: old $bo s, new $bn s, vdb_render $bv s | old/new $(echo "scale=3;$bo/$bn" | bc), vdb_render/new $(echo "scale=3;$bv/$bn" | bc), vdb_render/old $(echo "scale=3;$bv/$bo" | bc) | images $same"
rm -rf "$tmp"
