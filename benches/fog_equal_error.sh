#!/usr/bin/env bash
# Fog render at equal error, whole process from the shell: for each target RGB RMSE (against a
# converged nimbus reference of data/scenes/bunny_vdb_render.toml), the fastest vdb_render setting
# (primary/shadow step, gain 0, cutoff 1e-6: nimbus's model) and the fastest nimbus setting (step,
# shadow step, lighting strategy) that reach it, then those two timed interleaved (A B A B ...),
# best of N (docs/BENCHMARKS.md, "Fog at equal error against vdb_render").
#
#   benches/fog_equal_error.sh                          # 640x480, targets 2e-2 and 1e-2, best of 5
#   NIMBUS_BENCH_RES=320x240 NIMBUS_BENCH_ROUNDS=3 benches/fog_equal_error.sh
#   NIMBUS_BENCH_FRESH=1 benches/fog_equal_error.sh     # render the reference again
#
# The reference (1/4-voxel step, 1/2-voxel shadow step, 4x4 samples, cutoff 1e-6) is cached in
# target/fog-equal-error/ under a name holding the resolution and settings. RMSE is computed by
# examples/exr_compare.rs (the metric of `nimbus tradeoff`: premultiplied RGB over every pixel).
# Ratio = vdb_render time / nimbus time: above 1 nimbus is faster.
set -euo pipefail

. "$(dirname "$0")/vdb_render_prelude.sh"
ensure_compare || { echo "cannot build examples/exr_compare.rs" >&2; exit 2; }

RES=${NIMBUS_BENCH_RES:-640x480}
ROUNDS=${NIMBUS_BENCH_ROUNDS:-5}
TARGETS=${NIMBUS_BENCH_TARGETS:-2e-2 1e-2}
SCENE=$ROOT/data/scenes/bunny_vdb_render.toml
VDB=$ROOT/data/bunny_fog.vdb
CAM=(-translate 0,5,30 -lookat 0,4.8,0 -fov 40)
CACHE=$ROOT/target/fog-equal-error
REF_SETTINGS=(--step-voxels 0.25 --shadow-step-voxels 0.5 --samples 4 --cutoff 1e-6)
REF=$CACHE/reference_${RES}_step0.25_shadow0.5_4x4_cutoff1e-6.exr
mkdir -p "$CACHE"
if [ ! -f "$REF" ] || [ -n "${NIMBUS_BENCH_FRESH:-}" ]; then
    echo "rendering the reference ($RES, ${REF_SETTINGS[*]}); cached as $REF ..." >&2
    "$NIMBUS" render "$SCENE" -o "$REF.tmp.exr" --res "$RES" "${REF_SETTINGS[@]}" >/dev/null 2>&1
    mv "$REF.tmp.exr" "$REF"
fi

W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
# timed OUT CMD...: one run of CMD (which writes the image OUT); prints its wall time.
timed() {
    local out=$1; shift
    /usr/bin/time -f "%e" -o "$W/t" "$@" >/dev/null 2>"$W/err" || { echo "failed: $*" >&2; cat "$W/err" >&2; exit 1; }
    cat "$W/t"
}
rmse() { "$COMPARE" "$REF" "$1" | awk '{ print $2 }'; }

# Candidates. vdb_render: "step shadowstep" in voxels. nimbus: "step shadow lighting res".
VDB_SET=("2 3" "1 3" "1 2" "1 1" "0.5 2" "0.5 1" "0.5 0.5" "0.25 0.5" "0.25 0.25" "0.125 0.25")
NIM_SET=()
for st in 8 4 2 1; do
    for sh in 6 3; do
        NIM_SET+=("$st $sh brute -" "$st $sh dsm 128" "$st $sh dsm 256" "$st $sh voxel 4" "$st $sh voxel 2")
    done
done
echo "screening: every candidate once (time, RMSE) ..." >&2
: > "$W/screen"
for s in "${VDB_SET[@]}"; do
    set -- $s
    t=$(timed "$W/v.exr" vdb_render "$VDB" "$W/v.exr" -res "$RES" "${CAM[@]}" -step "$1" -shadowstep "$2" -gain 0 -cutoff 1e-6 -cpus 2)
    echo "vdb|$s|$t|$(rmse "$W/v.exr")" >> "$W/screen"
done
for s in "${NIM_SET[@]}"; do
    set -- $s
    extra=(); [ "$3" != brute ] && extra=(--lighting "$3" --lighting-res "$4")
    t=$(timed "$W/n.exr" "$NIMBUS" render "$SCENE" -o "$W/n.exr" --res "$RES" --step-voxels "$1" --shadow-step-voxels "$2" --threads 2 "${extra[@]}")
    echo "nimbus|$s|$t|$(rmse "$W/n.exr")" >> "$W/screen"
done

# fastest WHO TARGET: the setting with the smallest screening time whose RMSE is at most TARGET.
fastest() { awk -F'|' -v w="$1" -v e="$2" '$1 == w && $4 + 0 <= e + 0 { if (!n++ || $3 < t) { t = $3; s = $2 } } END { print s }' "$W/screen"; }
field() { awk -F'|' -v w="$1" -v s="$2" -v k="$3" '$1 == w && $2 == s { print $k; exit }' "$W/screen"; }

echo
echo "nimbus $NIMBUS (commit $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo '?')), $(nproc) cores, $(uptime | sed 's/.*load average/load average/')"
echo "scene data/scenes/bunny_vdb_render.toml at $RES; reference: ${REF_SETTINGS[*]}"
echo
echo "Screening (one run each, wall s, RMSE):"
echo
echo "| renderer | setting | s | RMSE |"
echo "|---|---|---:|---:|"
awk -F'|' '{ printf "| %s | %s | %.2f | %.3e |\n", $1, $2, $3, $4 }' "$W/screen"
echo
echo "| target RMSE | vdb_render step / shadow | RMSE | s (best of $ROUNDS) | nimbus step / shadow / lighting | RMSE | s (best of $ROUNDS) | vdb_render / nimbus |"
echo "|---:|---|---:|---:|---|---:|---:|---:|"
for e in $TARGETS; do
    sv=$(fastest vdb "$e"); sn=$(fastest nimbus "$e")
    if [ -z "$sv" ] || [ -z "$sn" ]; then
        echo "| $e | ${sv:-none reaches it} | | | ${sn:-none reaches it} | | | |"
        continue
    fi
    set -- $sv; vs=$1; vsh=$2
    set -- $sn; ns=$1; nsh=$2; nl=$3; nr=$4
    extra=(); [ "$nl" != brute ] && extra=(--lighting "$nl" --lighting-res "$nr")
    bv=""; bn=""
    for r in $(seq "$ROUNDS"); do
        tv=$(timed "$W/v.exr" vdb_render "$VDB" "$W/v.exr" -res "$RES" "${CAM[@]}" -step "$vs" -shadowstep "$vsh" -gain 0 -cutoff 1e-6 -cpus 2)
        tn=$(timed "$W/n.exr" "$NIMBUS" render "$SCENE" -o "$W/n.exr" --res "$RES" --step-voxels "$ns" --shadow-step-voxels "$nsh" --threads 2 "${extra[@]}")
        bv=$(awk -v a="$bv" -v b="$tv" 'BEGIN { print (a == "" || b < a) ? b : a }')
        bn=$(awk -v a="$bn" -v b="$tn" 'BEGIN { print (a == "" || b < a) ? b : a }')
    done
    awk -v e="$e" -v sv="$vs / $vsh" -v ev="$(field vdb "$sv" 4)" -v tv="$bv" \
        -v sn="$ns / $nsh / $nl $([ "$nl" != brute ] && echo "$nr")" -v en="$(field nimbus "$sn" 4)" -v tn="$bn" 'BEGIN {
        printf "| %s | %s | %.3e | %.2f | %s | %.3e | %.2f | %.2f |\n", e, sv, ev, tv, sn, en, tn, tv / tn }'
done
