#!/bin/sh
# Issue 15: whole-process `nimbus mesh2ls` (default --sign winding) against
# `vdb_tool -read IN.obj -mesh2ls d=DIM -o OUT.vdb` on open meshes and the big star prism,
# interleaved (A B A B ...), best of ROUNDS. Usage (from the repository root):
#   benches/mesh2ls_open_vs_vdb_tool.sh [NIMBUS_BINARY] [ROUNDS]
# Prints one line per run and, per mesh, best times and the ratio vdb_tool / nimbus.
set -e
NIMBUS=${1:-target/release/nimbus}
ROUNDS=${2:-3}
DIR=${TMPDIR:-/tmp}/nimbus_mesh2ls_bench
python3 benches/mesh2ls_meshes.py data/bunny.obj "$DIR"
uptime
git log -1 --format='commit %h' 2>/dev/null || true
t() { /usr/bin/time -f %e "$@" 2>&1 >/dev/null | tail -1; }
# mesh-for-nimbus  mesh-for-vdb_tool  dim
for spec in "bunny_holes5 bunny_holes5 256" "bunny_top15 bunny_top15 256" "room room 256" \
            "star star_centre 64" "star star_centre 256"; do
    set -- $spec
    bn=1e9; bv=1e9
    for r in $(seq "$ROUNDS"); do
        a=$(t "$NIMBUS" mesh2ls "$DIR/$1.obj" -o "$DIR/n.vdb" --dim "$3")
        b=$(t vdb_tool -quiet -read "$DIR/$2.obj" -mesh2ls d="$3" -o "$DIR/v.vdb")
        echo "  $1 dim $3 round $r: nimbus $a s, vdb_tool $b s"
        bn=$(echo "$a $bn" | awk '{print ($1<$2)?$1:$2}')
        bv=$(echo "$b $bv" | awk '{print ($1<$2)?$1:$2}')
    done
    echo "$1 dim $3: nimbus $bn s, vdb_tool $bv s, vdb_tool/nimbus $(echo "$bv $bn" | awk '{printf "%.2f", $1/$2}')"
done
uptime
