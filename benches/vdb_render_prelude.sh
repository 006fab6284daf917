# Sourced by the benches that time nimbus against vdb_render (fog_equal_error.sh,
# surface_vs_vdb_render.sh): the repository root, the two binaries, and the tools they need.
# `ensure_compare` builds examples/exr_compare.rs when it is missing and fails if it cannot.
ROOT=$(cd "$(dirname "$0")/.." && pwd)
NIMBUS=${NIMBUS:-$ROOT/target/release/nimbus}
COMPARE=${COMPARE:-$ROOT/target/release/examples/exr_compare}
[ -x "$NIMBUS" ] || { echo "build first: cargo build --release ($NIMBUS missing)" >&2; exit 2; }
command -v vdb_render >/dev/null || { echo "vdb_render not found (Debian package libopenvdb-tools)" >&2; exit 2; }
[ -x /usr/bin/time ] || { echo "/usr/bin/time not found (Debian package time)" >&2; exit 2; }
ensure_compare() {
    [ -x "$COMPARE" ] || (cd "$ROOT" && cargo build --release --example exr_compare >/dev/null 2>&1)
}
