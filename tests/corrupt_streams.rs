//! Corrupted compressed voxel data: blosc- and zip-compressed `.vdb` files written by OpenVDB's
//! own `vdb_tool`, with bytes flipped in the compressed leaf chunks (their sizes, blosc headers
//! and data). Each is read by `nimbus info` and by OpenVDB's `vdb_print` in a child process:
//! nimbus must exit 0 or 2, never die on a signal, and must refuse every damaged chunk size or
//! blosc header (the cases where OpenVDB itself copies past its buffers).

mod common;

use common::{Lcg, s, vdb_tool};
use nimbus::grid::GridClass;
use nimbus::vdb::{self, Compression, WriteOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Byte offsets of the compressed chunks of a file: an int64 size followed by a blosc header
/// whose `cbytes` equals it (blosc), or by a zlib header (zip).
fn chunks(b: &[u8], blosc: bool) -> Vec<usize> {
    let mut out = Vec::new();
    for k in 0..b.len().saturating_sub(24) {
        let size = i64::from_le_bytes(b[k..k + 8].try_into().unwrap());
        if size <= 16 || size as usize > b.len() - k - 8 {
            continue;
        }
        let h = &b[k + 8..];
        let ok = if blosc {
            h[0] == 2 && h[1] == 1 && h[3] == 4 && i32::from_le_bytes(h[12..16].try_into().unwrap()) as i64 == size
        } else {
            h[0] == 0x78 && ((u16::from(h[0]) << 8) | u16::from(h[1])) % 31 == 0
        };
        if ok {
            out.push(k);
        }
    }
    out
}

/// How one damaged copy was made.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Damage {
    /// The chunk's size made negative (sign bit), huge, or off by one.
    Size,
    /// A blosc header field (nbytes, blocksize, cbytes, typesize) changed.
    Header,
    /// Bits flipped in the compressed bytes themselves.
    Data,
}

fn damaged(dir: &Path, good: &[u8], codec: &str, rng: &mut Lcg, n: usize) -> Vec<(PathBuf, Damage)> {
    let blosc = codec == "blosc";
    let at = chunks(good, blosc);
    assert!(at.len() > 20, "{codec}: only {} chunks found", at.len());
    let mut out = Vec::new();
    for i in 0..n {
        let mut b = good.to_vec();
        let k = at[rng.range(0, at.len() as i32 - 1) as usize];
        let damage = match i % 3 {
            0 => {
                match i % 4 {
                    0 => b[k + 7] ^= 0x80,                 // negative: "uncompressed" of 2^63 bytes
                    1 => b[k + 6] ^= 1 << rng.range(0, 7), // huge
                    2 => b[k] ^= 1,                        // off by one
                    _ => b[k + 1] ^= 1 << rng.range(0, 7), // off by 256..
                }
                Damage::Size
            }
            1 if blosc => {
                let field = [3usize, 4, 5, 8, 9, 12, 13][rng.range(0, 6) as usize];
                b[k + 8 + field] ^= 1 << rng.range(0, 7);
                Damage::Header
            }
            _ => {
                let size = i64::from_le_bytes(good[k..k + 8].try_into().unwrap()) as usize;
                let start = k + 8 + if blosc { 16 } else { 2 };
                for _ in 0..rng.range(1, 3) {
                    let p = start + rng.range(0, (size - (start - k - 8)) as i32 - 1) as usize;
                    b[p] ^= 1 << rng.range(0, 7);
                }
                Damage::Data
            }
        };
        let p = dir.join(format!("{codec}{i}.vdb"));
        std::fs::write(&p, &b).unwrap();
        out.push((p, damage));
    }
    out
}

fn run(cmd: &str, args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(cmd).args(args).output().unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn corrupted_blosc_and_zip_chunks_are_errors_not_crashes() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Lcg(15);
    let mut vdb_print_crashes = 0;
    let mut crashes_by = std::collections::BTreeMap::new();
    let mut failures = Vec::new();
    for codec in ["blosc", "zip"] {
        let name = format!("{codec}.vdb");
        // OpenVDB never zips level sets or fog volumes (Archive::setGridCompression), so the zip
        // file is vdb_tool's fog re-classed as "unknown" and written by OpenVDB's writer.
        vdb_tool(dir.path(), &["-quiet", "-sphere", "r=1.0", "d=40", "-ls2fog", "-o", "codec=blosc", "fog.vdb"]);
        if codec == "blosc" {
            std::fs::rename(dir.path().join("fog.vdb"), dir.path().join(&name)).unwrap();
        } else {
            let mut f = vdb::read_file(&dir.path().join("fog.vdb"), None).unwrap();
            let (mut g, _) = f.grids.remove(0);
            g.class = GridClass::Unknown;
            let opts = WriteOptions { compression: Compression::Zip, half: false };
            vdb::write_file(&dir.path().join(&name), &[g], opts).unwrap();
        }
        let good = std::fs::read(dir.path().join(&name)).unwrap();
        let (code, err) = run(env!("CARGO_BIN_EXE_nimbus"), &["info", s(&dir.path().join(&name))]);
        assert_eq!(code, Some(0), "the undamaged {codec} file: {err}");
        for (p, damage) in damaged(dir.path(), &good, codec, &mut rng, 60) {
            let (vp, _) = run("vdb_print", &["-l", s(&p)]);
            if vp.is_none() {
                vdb_print_crashes += 1;
                *crashes_by.entry(format!("{codec} {damage:?}")).or_insert(0) += 1;
            }
            // `info` reads through OpenVDB's leaves, `convert` decodes them straight into
            // native blocks (deferred decoding): both must refuse the same way.
            let out = dir.path().join("converted.vdb");
            for args in [vec!["info", s(&p)], vec!["convert", s(&p), s(&out)]] {
                let (code, err) = run(env!("CARGO_BIN_EXE_nimbus"), &args);
                let refused = code == Some(2) && err.contains("corrupt");
                let ok = match damage {
                    // Every damaged size or blosc header is refused, whatever OpenVDB would do.
                    Damage::Size | Damage::Header => refused,
                    // Damaged data may still decompress (blosc has no checksum): 0 or a clean 2.
                    Damage::Data => code == Some(0) || code == Some(2),
                };
                if !ok {
                    failures.push(format!("{} ({damage:?}; vdb_print {vp:?}): nimbus {}: exit {code:?}: {err}", p.display(), args[0]));
                }
            }
        }
    }
    eprintln!("vdb_print died on a signal on {vdb_print_crashes} of 120 damaged files: {crashes_by:?}");
    assert!(failures.is_empty(), "{} damaged files not refused cleanly:\n{}", failures.len(), failures.join("\n"));
}
