#!/bin/sh
# Cost of render-time motion blur against the static render at equal noise (docs/BENCHMARKS.md).
# Scene: data/scenes/plume_motion.toml (modeled plume, velocity grid from its points, centred 180°
# shutter). Static = the same scene with --shutter 0,0. Noise of a setting = RMS difference of two
# seeds / √2 (oiiotool --diff). Whole-process wall times, settings interleaved, best of REPS.
#   sh benches/motion_blur.sh [NIMBUS] [REPS]
set -eu
NIMBUS=${1:-target/release/nimbus}
REPS=${2:-3}
SCENE=data/scenes/plume_motion.toml
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
run() { # name shutter samples seed
    s=$(date +%s.%N)
    "$NIMBUS" render "$SCENE" --shutter "$2" --samples "$3" --seed "$4" -o "$OUT/$1_$4.exr" >/dev/null 2>&1
    e=$(date +%s.%N)
    echo "$e - $s" | bc
}
CONFIGS="static:0,0:2 blur:-0.25,0.25:2 blur:-0.25,0.25:3 blur:-0.25,0.25:4 static:0,0:3"
for c in $CONFIGS; do echo "$c" | tr ':' ' ' >/dev/null; done
printf '| setting | samples | best wall s | noise (RMS) |\n|---|---:|---:|---:|\n'
for c in $CONFIGS; do eval "best_$(echo "$c" | tr ':,.-' '____')=999"; done
for r in $(seq "$REPS"); do
    for c in $CONFIGS; do
        name=$(echo "$c" | cut -d: -f1); sh=$(echo "$c" | cut -d: -f2); n=$(echo "$c" | cut -d: -f3)
        key=$(echo "$c" | tr ':,.-' '____')
        t=$(run "${name}$n" "$sh" "$n" 1)
        eval "b=\$best_$key"
        if [ "$(echo "$t < $b" | bc)" = 1 ]; then eval "best_$key=$t"; fi
    done
done
for c in $CONFIGS; do
    name=$(echo "$c" | cut -d: -f1); sh=$(echo "$c" | cut -d: -f2); n=$(echo "$c" | cut -d: -f3)
    key=$(echo "$c" | tr ':,.-' '____')
    run "${name}$n" "$sh" "$n" 2 >/dev/null
    rms=$(oiiotool "$OUT/${name}${n}_1.exr" "$OUT/${name}${n}_2.exr" --diff 2>&1 | sed -n 's/.*RMS error = \([0-9.e+-]*\).*/\1/p' | head -1)
    noise=$(echo "$rms / sqrt(2)" | bc -l | xargs printf '%.5f')
    eval "b=\$best_$key"
    printf '| %s (shutter %s) | %s² | %.2f | %s |\n' "$name" "$sh" "$n" "$b" "$noise"
done
