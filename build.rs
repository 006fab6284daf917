//! Builds the OpenVDB shim (`ffi/nimbus_vdb.cpp`) and generates its Rust bindings, and the
//! OpenImageIO shim (`ffi/nimbus_oiio.cpp`, bound by hand in `src/oiio/sys.rs`).
//!
//! Needs OpenVDB's headers and library, Boost headers, TBB, Imath, OpenImageIO, pkg-config and
//! libclang.

use std::env;
use std::path::{Path, PathBuf};

const DEBIAN_PACKAGES: &str =
    "libopenvdb-dev libboost-dev libtbb-dev libimath-dev libopenimageio-dev libclang-dev pkg-config";
const HEADER: &str = "ffi/nimbus_vdb.h";
const SOURCE: &str = "ffi/nimbus_vdb.cpp";
const OIIO_HEADER: &str = "ffi/nimbus_oiio.h";
const OIIO_SOURCE: &str = "ffi/nimbus_oiio.cpp";

fn missing(what: &str) -> ! {
    panic!(
        "\n\nnimbus cannot build its OpenVDB / OpenImageIO bridges: {what}.\n\
         On Debian/Ubuntu install the build dependencies with:\n\n    \
         apt-get install {DEBIAN_PACKAGES}\n\n"
    );
}

/// Include directories of a pkg-config package (links it too); stops with install advice.
fn probe(name: &str) -> pkg_config::Library {
    pkg_config::Config::new()
        .cargo_metadata(true)
        .probe(name)
        .unwrap_or_else(|e| missing(&format!("pkg-config cannot find `{name}` ({e})")))
}

/// Whether `rel` exists under one of the include directories or /usr/include.
fn header_exists(rel: &str, include_dirs: &[PathBuf]) -> bool {
    include_dirs
        .iter()
        .map(PathBuf::as_path)
        .chain([Path::new("/usr/include"), Path::new("/usr/local/include")])
        .any(|d| d.join(rel).is_file())
}

fn main() {
    println!("cargo:rerun-if-changed={HEADER}");
    println!("cargo:rerun-if-changed={SOURCE}");
    println!("cargo:rerun-if-changed=ffi/nimbus_points.h");
    println!("cargo:rerun-if-changed=ffi/nimbus_points.cpp");
    println!("cargo:rerun-if-changed={OIIO_HEADER}");
    println!("cargo:rerun-if-changed={OIIO_SOURCE}");
    println!("cargo:rerun-if-changed=build.rs");

    let tbb = probe("tbb");
    let imath = probe("Imath");
    let mut include_dirs: Vec<PathBuf> = Vec::new();
    include_dirs.extend(tbb.include_paths.iter().cloned());
    include_dirs.extend(imath.include_paths.iter().cloned());

    if !header_exists("openvdb/openvdb.h", &include_dirs) {
        missing("the OpenVDB headers (openvdb/openvdb.h) are not installed");
    }
    if !header_exists("boost/version.hpp", &include_dirs) {
        missing("the Boost headers (boost/version.hpp) are not installed");
    }
    if let Err(e) = clang_sys_available() {
        missing(&format!("libclang cannot be loaded ({e})"));
    }

    let mut build = cc::Build::new();
    build
        .cpp(true)
        .std("c++17")
        .file(SOURCE)
        .file("ffi/nimbus_points.cpp")
        .include("ffi")
        .pic(true)
        .warnings(true)
        .extra_warnings(true)
        // OpenVDB's templates are far too slow unoptimized, also in debug builds.
        .opt_level(2)
        // As Debian builds libopenvdb: OpenVDB's `assert`s off (one sits in every
        // `TypedAttributeArray::data()`); the shim validates its input itself.
        .define("NDEBUG", None)
        .debug(false);
    for dir in &include_dirs {
        build.include(dir);
    }
    build.compile("nimbus_vdb");
    build_oiio_shim();

    // OpenVDB has no pkg-config file on Debian; tbb and Imath were linked by `probe`, and cc
    // adds the C++ standard library.
    println!("cargo:rustc-link-lib=openvdb");

    let out = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR is set by cargo"));
    bindgen::Builder::default()
        .header(HEADER)
        .rust_edition(bindgen::RustEdition::Edition2024)
        .allowlist_function("nvdb_.*")
        .allowlist_type("nvdb_.*")
        .allowlist_var("NVDB_.*")
        .default_enum_style(bindgen::EnumVariation::Consts)
        .prepend_enum_name(false)
        .derive_default(true)
        .layout_tests(false)
        .generate()
        .unwrap_or_else(|e| missing(&format!("bindgen failed on {HEADER} ({e})")))
        .write_to_file(out.join("nimbus_vdb_sys.rs"))
        .expect("cannot write the generated bindings to OUT_DIR");
}

/// The OpenImageIO shim: deep OpenEXR read/write (its C API is bound by hand in `src/oiio/sys.rs`).
///
/// Built as its own shared library (`OUT_DIR/libnimbus_oiio.so`), which `oiio::sys` loads on first
/// use: linking OpenImageIO into the binary would load its 240-odd dependent libraries at every
/// start of every command (0.17 s), though only deep EXRs need it.
fn build_oiio_shim() {
    let oiio = pkg_config::Config::new()
        .cargo_metadata(false)
        .probe("OpenImageIO")
        .unwrap_or_else(|e| missing(&format!("pkg-config cannot find `OpenImageIO` ({e})")));
    let mut dirs = oiio.include_paths.clone();
    dirs.extend(probe("Imath").include_paths);
    if !header_exists("OpenImageIO/deepdata.h", &dirs) {
        missing("the OpenImageIO headers (OpenImageIO/deepdata.h) are not installed");
    }
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let so = out.join("libnimbus_oiio.so");
    let compiler = cc::Build::new().cpp(true).get_compiler();
    let mut cmd = compiler.to_command();
    cmd.args(["-shared", "-fPIC", "-O2", "-std=c++17", "-Wall", "-Wextra", "-Iffi", "-o"]).arg(&so).arg(OIIO_SOURCE);
    for d in &dirs {
        cmd.arg(format!("-I{}", d.display()));
    }
    for d in &oiio.link_paths {
        cmd.arg(format!("-L{}", d.display()));
    }
    for l in &oiio.libs {
        cmd.arg(format!("-l{l}"));
    }
    let status = cmd.status().unwrap_or_else(|e| missing(&format!("cannot run the C++ compiler for {OIIO_SOURCE} ({e})")));
    if !status.success() {
        missing(&format!("{OIIO_SOURCE} did not compile into {}", so.display()));
    }
    println!("cargo:rustc-env=NIMBUS_OIIO_SO={}", so.display());
}

/// Look for libclang where bindgen (via clang-sys) looks, so a missing libclang gets the
/// install advice instead of a bare panic from deep inside bindgen.
fn clang_sys_available() -> Result<(), String> {
    if env::var_os("LIBCLANG_PATH").is_some() {
        return Ok(());
    }
    let has_libclang = |dir: &Path| {
        std::fs::read_dir(dir).is_ok_and(|entries| {
            entries.flatten().any(|e| {
                let name = e.file_name();
                let name = name.to_string_lossy();
                name.starts_with("libclang") && name.contains(".so")
            })
        })
    };
    let mut dirs: Vec<PathBuf> = [
        "/usr/lib/x86_64-linux-gnu",
        "/usr/lib/aarch64-linux-gnu",
        "/usr/lib",
        "/usr/local/lib",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    // Debian keeps libclang under /usr/lib/llvm-N/lib.
    if let Ok(entries) = std::fs::read_dir("/usr/lib") {
        dirs.extend(
            entries
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with("llvm-"))
                .map(|e| e.path().join("lib")),
        );
    }
    if dirs.iter().any(|d| has_libclang(d)) {
        Ok(())
    } else {
        Err("no libclang shared library found (set LIBCLANG_PATH to its directory)".into())
    }
}
