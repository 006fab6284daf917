#!/usr/bin/env bash
# Level-set surface render, whole process from the shell: `nimbus render --shader headlight` against
# `vdb_render -shader diffuse` (the same headlight, |n·d|), interleaved in one run (A B A B ...),
# best of N wall times, with user+sys CPU beside them (docs/BENCHMARKS.md, "Rendering a level set as
# a surface"). Also an empty frame (camera turned away: file read, image, EXR only) and the
# agreement of the two images (coverage and RGB RMSE where both hit, by examples/exr_compare.rs).
#
#   benches/surface_vs_vdb_render.sh                  # 640x480 and 1920x1080, best of 5
#   NIMBUS_BENCH_ROUNDS=3 NIMBUS_BENCH_RES="640x480" benches/surface_vs_vdb_render.sh
#
# Ratio = vdb_render time / nimbus time: above 1 nimbus is faster.
set -euo pipefail

. "$(dirname "$0")/vdb_render_prelude.sh"
ensure_compare || COMPARE=""

ROUNDS=${NIMBUS_BENCH_ROUNDS:-5}
RESS=${NIMBUS_BENCH_RES:-640x480 1920x1080}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
LS=$W/bunny_ls.vdb
"$NIMBUS" mesh2ls "$ROOT/data/bunny.obj" -o "$LS" --dim 256 >/dev/null 2>&1

CAM="0,5,30"; LOOK="0,4.8,0"; AWAY="0,4.8,60"
# run NAME CMD...: one timed run; appends "NAME wall cpu" to $W/times.
run() {
    local name=$1; shift
    /usr/bin/time -f "%e %U %S" -o "$W/t" "$@" >/dev/null 2>"$W/err" || { echo "failed: $*" >&2; cat "$W/err" >&2; exit 1; }
    awk -v n="$name" '{ printf "%s %s %.3f\n", n, $1, $2 + $3 }' "$W/t" >> "$W/times"
}
: > "$W/times"
for r in $(seq "$ROUNDS"); do
    echo "round $r of $ROUNDS..." >&2
    for res in $RESS; do
        for view in hit empty; do
            look=$LOOK; [ $view = empty ] && look=$AWAY
            run "$res:$view:vdb" vdb_render "$LS" "$W/v_${res}_${view}.exr" -res "$res" -shader diffuse -translate "$CAM" -lookat "$look" -fov 40 -cpus 2
            run "$res:$view:nimbus" "$NIMBUS" render "$LS" -o "$W/n_${res}_${view}.exr" --res "$res" --shader headlight --translate "$CAM" --lookat "$look" --fov 40 --threads 2
        done
    done
done

best() { awk -v k="$1" '$1 == k { if (!n++ || $2 < t) t = $2 } END { print t }' "$W/times"; }
bestcpu() { awk -v k="$1" '$1 == k { if (!n++ || $3 < t) t = $3 } END { print t }' "$W/times"; }
echo
echo "nimbus $NIMBUS (commit $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo '?')), $(nproc) cores, $(uptime | sed 's/.*load average/load average/'), best of $ROUNDS"
echo
echo "| resolution | frame | vdb_render s | nimbus s | vdb_render / nimbus | vdb_render CPU s | nimbus CPU s | CPU ratio |"
echo "|---|---|---:|---:|---:|---:|---:|---:|"
for res in $RESS; do
    for view in hit empty; do
        awk -v r="$res" -v v="$view" -v tv="$(best "$res:$view:vdb")" -v tn="$(best "$res:$view:nimbus")" \
            -v cv="$(bestcpu "$res:$view:vdb")" -v cn="$(bestcpu "$res:$view:nimbus")" 'BEGIN {
            printf "| %s | %s | %.3f | %.3f | %.2f | %.3f | %.3f | %.2f |\n", r, (v == "hit" ? "bunny" : "empty (looking away)"), tv, tn, tv / tn, cv, cn, cv / cn }'
    done
done
if [ -n "$COMPARE" ]; then
    echo
    for res in $RESS; do
        echo "agreement at $res: $("$COMPARE" "$W/v_${res}_hit.exr" "$W/n_${res}_hit.exr")"
    done
fi
