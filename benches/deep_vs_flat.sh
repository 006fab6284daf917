#!/bin/bash
# Deep vs flat EXR on data/scenes/bunny.toml (480x360, 2x2 samples), interleaved, 3 rounds.
cd "$(dirname "$0")/.."; N=target/release/nimbus; S=data/scenes/bunny.toml; D=${OUT:-out}/bench_deep; mkdir -p $D
for r in 1 2 3; do
  for tol in 0.001 0.01; do
    $N render $S -o $D/flat_$tol.exr --deep $D/deep_$tol.exr --deep-tolerance $tol --threads 2 2>&1 | grep -E "^(exr|deep):" | sed "s/^/round $r tol $tol: /"
  done
done
ls -l $D/*.exr
for tol in 0.001 0.01; do
  oiiotool $D/deep_$tol.exr --flatten -o $D/fl_$tol.exr
  oiiotool $D/flat_$tol.exr --ch R,G,B,A $D/fl_$tol.exr --ch R,G,B,A --sub --abs -o $D/absdiff_$tol.exr
  echo "tol $tol |flatten - flat|:"; oiiotool --stats $D/absdiff_$tol.exr | grep -E "Max|Avg"
done
