#!/bin/sh
# Issue 15, big n-gons: whole-process `nimbus mesh2ls` on the 8 000-corner star and convex
# prisms (n-gon caps) against `vdb_tool -read IN_centre.obj -mesh2ls d=DIM` (vdb_tool refuses
# 8000-gons, so it reads the same surface fanned from the caps' centres), at --dim 64 and 256,
# interleaved (A [B] V A [B] V ...), best of ROUNDS. An optional second nimbus binary (e.g. the
# build before a change) runs in the same loop. Usage (from the repository root):
#   benches/mesh2ls_ngons_vs_vdb_tool.sh [NIMBUS] [ROUNDS] [NIMBUS_BEFORE]
set -e
NIMBUS=${1:-target/release/nimbus}
ROUNDS=${2:-3}
BEFORE=${3:-}
DIR=${TMPDIR:-/tmp}/nimbus_mesh2ls_bench
python3 benches/mesh2ls_meshes.py data/bunny.obj "$DIR"
uptime
git log -1 --format='commit %h' 2>/dev/null || true
t() { /usr/bin/time -f %e "$@" 2>&1 >/dev/null | tail -1; }
min() { echo "$1 $2" | awk '{print ($1<$2)?$1:$2}'; }
for spec in "star 64" "star 256" "circle 64" "circle 256"; do
    set -- $spec
    bn=1e9; bb=1e9; bv=1e9
    for r in $(seq "$ROUNDS"); do
        a=$(t "$NIMBUS" mesh2ls "$DIR/$1.obj" -o "$DIR/n.vdb" --dim "$2")
        bn=$(min "$a" "$bn")
        if [ -n "$BEFORE" ]; then
            b=$(t "$BEFORE" mesh2ls "$DIR/$1.obj" -o "$DIR/b.vdb" --dim "$2")
            bb=$(min "$b" "$bb")
        else
            b=-
        fi
        v=$(t vdb_tool -quiet -read "$DIR/${1}_centre.obj" -mesh2ls d="$2" -o "$DIR/v.vdb")
        bv=$(min "$v" "$bv")
        echo "  $1 dim $2 round $r: nimbus $a s, before $b s, vdb_tool $v s"
    done
    line="$1 dim $2: nimbus $bn s, vdb_tool $bv s, vdb_tool/nimbus $(echo "$bv $bn" | awk '{printf "%.2f", $1/$2}')"
    if [ -n "$BEFORE" ]; then
        line="$line; before $bb s, vdb_tool/before $(echo "$bv $bb" | awk '{printf "%.2f", $1/$2}')"
    fi
    echo "$line"
done
uptime
