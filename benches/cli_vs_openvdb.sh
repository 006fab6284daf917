#!/usr/bin/env bash
# Whole-process file commands, nimbus against the OpenVDB tool doing the same work, interleaved in
# one run (A B A B ...), best of N wall times, peak RSS and output sizes (docs/BENCHMARKS.md,
# "File commands against OpenVDB's tools").
#
#   benches/cli_vs_openvdb.sh              # full: mesh2ls 128..1024, csg 256/512, convert/info on 1024
#   NIMBUS_BENCH_QUICK=1 benches/cli_vs_openvdb.sh   # one round, small sizes (a minute or two)
#   NIMBUS_BENCH_ROUNDS=5 benches/cli_vs_openvdb.sh  # more rounds
#   NIMBUS_BENCH_ONLY="convert info" benches/cli_vs_openvdb.sh  # only these rows (mesh2ls csg convert info)
#
# Rows (ratio = OpenVDB tool time / nimbus time; above 1 nimbus is faster):
#   mesh2ls N : nimbus mesh2ls data/bunny.obj --dim N   vs  vdb_tool -read bunny.obj -mesh2ls d=N -o
#   csg N     : nimbus csg union A B (same voxel size)   vs  vdb_tool -read A B -union rebuild=false -o
#   convert   : nimbus convert LS OUT                    vs  vdb_tool -read LS -o OUT
#   info      : nimbus info LS                           vs  vdb_print -l LS
# Both sides write their default codec, which is the same: blosc + active mask.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
NIMBUS=${NIMBUS:-$ROOT/target/release/nimbus}
[ -x "$NIMBUS" ] || { echo "build first: cargo build --release ($NIMBUS missing)" >&2; exit 2; }
for t in vdb_tool vdb_print; do
    command -v $t >/dev/null || { echo "$t not found (Debian package libopenvdb-tools)" >&2; exit 2; }
done
[ -x /usr/bin/time ] || { echo "/usr/bin/time not found (Debian package time)" >&2; exit 2; }

if [ -n "${NIMBUS_BENCH_QUICK:-}" ]; then
    ROUNDS=${NIMBUS_BENCH_ROUNDS:-1}; MESH_DIMS="128 256"; CSG_DIMS="256"; FILE_DIM=512
else
    ROUNDS=${NIMBUS_BENCH_ROUNDS:-3}; MESH_DIMS="128 256 512 1024"; CSG_DIMS="256 512"; FILE_DIM=1024
fi

ONLY=${NIMBUS_BENCH_ONLY:-mesh2ls csg convert info}
want() { case " $ONLY " in *" $1 "*) return 0 ;; *) return 1 ;; esac; }
want mesh2ls || MESH_DIMS=""
want csg || CSG_DIMS=""

W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
OBJ=$ROOT/data/bunny.obj
# The second CSG operand: the bunny moved by a third of its width along x.
awk '$1 == "v" { printf "v %.9g %s %s\n", $2 + 0.33, $3, $4; next } { print }' "$OBJ" > "$W/bunny_moved.obj"
ext=$(awk '$1 == "v" { if (n++ == 0 || $2 < lo) lo = $2; if (n == 1 || $2 > hi) hi = $2;
                       if (n == 1 || $3 < ylo) ylo = $3; if (n == 1 || $3 > yhi) yhi = $3;
                       if (n == 1 || $4 < zlo) zlo = $4; if (n == 1 || $4 > zhi) zhi = $4 }
           END { e = hi - lo; if (yhi - ylo > e) e = yhi - ylo; if (zhi - zlo > e) e = zhi - zlo; printf "%.17g", e }' "$OBJ")

# run NAME CMD...: one timed run; appends "NAME seconds KiB" to $W/times.
run() {
    local name=$1; shift
    /usr/bin/time -f "%e %M" -o "$W/t" "$@" >/dev/null 2>"$W/err" || { echo "failed: $*" >&2; cat "$W/err" >&2; exit 1; }
    echo "$name $(cat "$W/t")" >> "$W/times"
}

echo "preparing inputs (level sets by nimbus mesh2ls)..." >&2
LS=$W/ls$FILE_DIM.vdb
"$NIMBUS" mesh2ls "$OBJ" -o "$LS" --dim "$FILE_DIM" 2>/dev/null
for n in $CSG_DIMS; do
    h=$(awk -v e="$ext" -v n="$n" 'BEGIN { printf "%.17g", e / n }')
    "$NIMBUS" mesh2ls "$OBJ" -o "$W/a$n.vdb" --voxel-size "$h" 2>/dev/null
    "$NIMBUS" mesh2ls "$W/bunny_moved.obj" -o "$W/b$n.vdb" --voxel-size "$h" 2>/dev/null
done

: > "$W/times"
for r in $(seq "$ROUNDS"); do
    echo "round $r of $ROUNDS..." >&2
    for n in $MESH_DIMS; do
        run "mesh2ls_$n:nimbus" "$NIMBUS" mesh2ls "$OBJ" -o "$W/n_m$n.vdb" --dim "$n"
        run "mesh2ls_$n:openvdb" vdb_tool -quiet -read "$OBJ" -mesh2ls d="$n" -o "$W/v_m$n.vdb"
    done
    for n in $CSG_DIMS; do
        run "csg_$n:nimbus" "$NIMBUS" csg union "$W/a$n.vdb" "$W/b$n.vdb" -o "$W/n_c$n.vdb"
        run "csg_$n:openvdb" vdb_tool -quiet -read "$W/a$n.vdb" "$W/b$n.vdb" -union rebuild=false -o "$W/v_c$n.vdb"
    done
    if want convert; then
        run "convert:nimbus" "$NIMBUS" convert "$LS" "$W/n_conv.vdb"
        run "convert:openvdb" vdb_tool -quiet -read "$LS" -o "$W/v_conv.vdb"
    fi
    if want info; then
        run "info:nimbus" "$NIMBUS" info "$LS"
        run "info:openvdb" vdb_print -l "$LS"
    fi
done

size() { [ -f "$1" ] && stat -c %s "$1" || echo 0; }
mib() { awk -v b="$1" 'BEGIN { printf "%.1f", b / 1048576 }'; }
best() { awk -v k="$1" '$1 == k { if (!n++ || $2 < t) t = $2 } END { print t }' "$W/times"; }
peak() { awk -v k="$1" '$1 == k { if (!n++ || $3 > m) m = $3 } END { printf "%.0f", m / 1024 }' "$W/times"; }

echo
echo "nimbus $NIMBUS (worktree at $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo '?')), $(nproc) cores, $(uptime | sed 's/.*load average/load average/'), best of $ROUNDS"
echo "level set for convert/info: nimbus mesh2ls data/bunny.obj --dim $FILE_DIM ($(mib "$(size "$LS")") MiB)"
echo
echo "| row | nimbus s | OpenVDB s | OpenVDB / nimbus | nimbus peak MiB | OpenVDB peak MiB | peak nimbus / OpenVDB | nimbus file MiB | OpenVDB file MiB |"
echo "|---|---:|---:|---:|---:|---:|---:|---:|---:|"
row() {
    local key=$1 label=$2 nf=$3 vf=$4
    local tn tv mn mv
    tn=$(best "$key:nimbus"); tv=$(best "$key:openvdb")
    mn=$(peak "$key:nimbus"); mv=$(peak "$key:openvdb")
    awk -v l="$label" -v tn="$tn" -v tv="$tv" -v mn="$mn" -v mv="$mv" -v sn="$nf" -v sv="$vf" 'BEGIN {
        r = (tn > 0) ? sprintf("%.2f", tv / tn) : "inf";
        printf "| %s | %.2f | %.2f | %s | %d | %d | %.2f | %s | %s |\n", l, tn, tv, r, mn, mv, mn / mv, sn, sv }'
}
for n in $MESH_DIMS; do
    row "mesh2ls_$n" "mesh2ls bunny --dim $n" "$(mib "$(size "$W/n_m$n.vdb")")" "$(mib "$(size "$W/v_m$n.vdb")")"
done
for n in $CSG_DIMS; do
    row "csg_$n" "csg union, equal transforms, $n" "$(mib "$(size "$W/n_c$n.vdb")")" "$(mib "$(size "$W/v_c$n.vdb")")"
done
if want convert; then
    row convert "convert (level set $FILE_DIM)" "$(mib "$(size "$W/n_conv.vdb")")" "$(mib "$(size "$W/v_conv.vdb")")"
fi
if want info; then row info "info vs vdb_print -l" "-" "-"; fi
