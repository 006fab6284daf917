//! The `nimbus` command line: parses arguments and calls the library.
//!
//! Binary-side modules (`cli/`): the clap definitions of `render` and the patch they make over a
//! scene, progress bars, the tradeoff plot and the counting allocator.

mod cli;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use nimbus::commands::{self, Engine, Mesh2LsOptions};
use nimbus::levelset::{CsgOp, VoxelSizing};
use nimbus::vdb::{Compression, WriteOptions};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "nimbus",
    version,
    about = "Production volume rendering toolkit that speaks OpenVDB"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Describe every grid of a .vdb file.
    Info {
        /// The .vdb file.
        file: PathBuf,
        /// Print one JSON document instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Read grids through nimbus's native fields and write them to a new .vdb.
    Convert {
        /// Input .vdb file.
        input: PathBuf,
        /// Output .vdb file (written atomically; never the input file).
        output: PathBuf,
        /// Grid to convert (repeatable, each once); default: all float and vec3s grids.
        #[arg(long = "grid", value_name = "NAME")]
        grids: Vec<String>,
        /// Also copy the grids nimbus does not convert (bool, int, double, points...) unchanged
        /// through OpenVDB; without it they are listed on stderr and left out.
        #[arg(long, conflicts_with = "grids")]
        pass_through: bool,
        /// File compression (auto: blosc + active mask, as OpenVDB's tools write; see docs/FILES.md).
        #[arg(long, value_enum, default_value_t = CompressionArg::Auto)]
        compression: CompressionArg,
        /// Store floats as 16-bit halves.
        #[arg(long)]
        half: bool,
    },
    /// Render a .vdb or a scene .toml to EXR (and optionally PNG); see docs/RENDER.md.
    Render(Box<cli::render::RenderArgs>),
    /// Convert a triangle mesh (.obj) to a narrow-band level set (.vdb).
    #[command(group(clap::ArgGroup::new("res").required(true).args(["voxel_size", "dim"])))]
    Mesh2ls {
        /// Input .obj mesh (world units).
        input: PathBuf,
        /// Output .vdb file (written atomically).
        #[arg(short, long)]
        output: PathBuf,
        /// Voxel edge length (world units).
        #[arg(long)]
        voxel_size: Option<f64>,
        /// Voxels along the mesh's longest bounding-box axis.
        #[arg(long)]
        dim: Option<u32>,
        /// Exterior half band (voxels); background = ext band × voxel size.
        #[arg(long, default_value_t = 3.0)]
        ext_band: f64,
        /// Interior half band (voxels).
        #[arg(long, default_value_t = 3.0)]
        int_band: f64,
        /// Implementation to use.
        #[arg(long, value_enum, default_value_t = EngineArg::Native)]
        engine: EngineArg,
        /// Inside/outside rule: `winding` (winding number > 1/2; native's default) or `flood`
        /// (flood fill from outside: open rooms are outside; OpenVDB's only rule).
        #[arg(long, value_enum)]
        sign: Option<SignArg>,
        /// Name of the output grid.
        #[arg(long, default_value = "ls")]
        name: String,
        /// File compression (auto: blosc + active mask, as OpenVDB's tools write).
        #[arg(long, value_enum, default_value_t = CompressionArg::Auto)]
        compression: CompressionArg,
    },
    /// Boolean operation on two level sets (resampled onto the finer grid if they differ).
    Csg {
        /// The operation.
        #[arg(value_enum)]
        op: CsgArg,
        /// First operand (.vdb).
        a: PathBuf,
        /// Second operand (.vdb).
        b: PathBuf,
        /// Output .vdb file (written atomically).
        #[arg(short, long)]
        output: PathBuf,
        /// Implementation to use.
        #[arg(long, value_enum, default_value_t = EngineArg::Native)]
        engine: EngineArg,
        /// Grid to use from each file (default: the first level set).
        #[arg(long)]
        grid: Option<String>,
        /// File compression (auto: blosc + active mask, as OpenVDB's tools write).
        #[arg(long, value_enum, default_value_t = CompressionArg::Auto)]
        compression: CompressionArg,
    },
    /// Compare two .vdb files grid by grid (docs/RENDER.md): exits 1 when any category that is not
    /// ignored differs.
    Diff {
        /// Reference .vdb.
        a: PathBuf,
        /// Compared .vdb.
        b: PathBuf,
        /// Grid to compare (repeatable; must exist in both files); default: every grid, by name.
        #[arg(long = "grid", value_name = "NAME")]
        grids: Vec<String>,
        /// Largest accepted absolute difference of a value (grid units; vectors: length).
        #[arg(long, default_value_t = 0.0)]
        tolerance: f64,
        /// Largest accepted distance (world units) between where the two transforms put any
        /// corner of the grids' data windows.
        #[arg(long, default_value_t = 0.0)]
        transform_tolerance: f64,
        /// Resample B onto A's transform when they differ (uniform level sets); the transform
        /// difference is then not counted.
        #[arg(long)]
        resample: bool,
        /// Categories not to count (comma-separated or repeated): grids, type, class,
        /// background, transform, metadata, file-metadata, topology, values, inactive, nonfinite.
        #[arg(long, value_delimiter = ',', value_name = "CATEGORY")]
        ignore: Vec<String>,
        /// Write the per-voxel differences (B - A, active where the grids differ) to this .vdb.
        #[arg(long, value_name = "OUT.vdb")]
        diff_grid: Option<PathBuf>,
        /// Print the report as JSON (non-finite numbers as "NaN", "Infinity", "-Infinity").
        #[arg(long)]
        json: bool,
    },
    /// Rasterize a scene's modeled volumes (docs/SCENE.md, Models) and write them to a .vdb.
    Model {
        /// Scene file (.toml) with [[volume]] model tables.
        scene: PathBuf,
        /// Output .vdb file (written atomically).
        #[arg(short, long)]
        output: PathBuf,
        /// Voxel edge in world units for every model (overrides the scene's).
        #[arg(long, conflicts_with = "resolution")]
        voxel_size: Option<f64>,
        /// Voxels along the longest axis of every model's bounds (overrides the scene's).
        #[arg(long)]
        resolution: Option<u32>,
        /// Refuse a model whose blocks would exceed this many MiB (default: half the memory).
        #[arg(long, value_name = "MIB")]
        max_memory: Option<f64>,
        /// Splat points into frustum buffers with nimbus or OpenVDB's FrustumRasterizer
        /// (openvdb: filter = "nearest", distribution = "uniform" only).
        #[arg(long, value_enum, default_value_t = EngineArg::Native)]
        engine: EngineArg,
    },
    /// Measure what each speed/accuracy setting of a scene costs and buys (docs/TRADEOFF.md).
    Tradeoff(cli::tradeoff::TradeoffArgs),
    /// Run the bundled demo and write its outputs to a directory.
    Demo {
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum SignArg {
    Winding,
    Flood,
}

impl From<SignArg> for nimbus::levelset::Sign {
    fn from(s: SignArg) -> nimbus::levelset::Sign {
        match s {
            SignArg::Winding => nimbus::levelset::Sign::Winding,
            SignArg::Flood => nimbus::levelset::Sign::Flood,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum EngineArg {
    Native,
    Openvdb,
}

impl From<EngineArg> for Engine {
    fn from(e: EngineArg) -> Engine {
        match e {
            EngineArg::Native => Engine::Native,
            EngineArg::Openvdb => Engine::OpenVdb,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum CsgArg {
    Union,
    Intersection,
    Difference,
}

#[derive(Clone, Copy, ValueEnum)]
enum CompressionArg {
    /// OpenVDB's own default: blosc + active mask (without blosc: active mask for level sets
    /// and fog, zip otherwise).
    Auto,
    /// Raw values.
    None,
    /// Active-mask compression alone (inactive background values not stored): fastest.
    Active,
    /// zlib + active mask (OpenVDB drops the zlib part for level sets and fog volumes).
    Zip,
    /// blosc + active mask.
    Blosc,
}

impl From<CompressionArg> for Compression {
    fn from(c: CompressionArg) -> Compression {
        match c {
            CompressionArg::Auto => Compression::Auto,
            CompressionArg::None => Compression::None,
            CompressionArg::Active => Compression::ActiveMask,
            CompressionArg::Zip => Compression::Zip,
            CompressionArg::Blosc => Compression::Blosc,
        }
    }
}

/// Counting allocator: lets `nimbus tradeoff` report each render's peak heap.
#[global_allocator]
static ALLOC: cli::alloc::CountingAlloc = cli::alloc::CountingAlloc;

/// Exit code of a user error (bad input, failed I/O); `diff` uses 1 for "different".
const EXIT_ERROR: i32 = 2;
/// Exit code of an internal error (a panic: a bug in nimbus, never the user's input).
const EXIT_INTERNAL: i32 = 3;

fn main() {
    ALLOC.enable();
    // A panic is a bug: say so, distinctly from a user error, with its own exit code. Worker
    // threads' panics reach here through rayon, which re-raises them on the calling thread.
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        let at = info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
        eprintln!("nimbus: internal error: {msg}{at} (this is a bug in nimbus; please report it)");
    }));
    let code = match std::panic::catch_unwind(|| run(Cli::parse())) {
        Ok(Ok(code)) => code,
        Ok(Err(e)) => {
            eprintln!("nimbus: error: {e:#}");
            EXIT_ERROR
        }
        Err(_) => EXIT_INTERNAL,
    };
    std::process::exit(code);
}

/// Run a command; `Ok` carries the exit code (1: `diff` found a difference above tolerance).
fn run(cli: Cli) -> Result<i32> {
    match cli.command {
        Command::Info { file, json } => {
            let report = nimbus::info::describe(&file)
                .with_context(|| format!("cannot describe {}", file.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.to_text());
            }
        }
        Command::Convert {
            input,
            output,
            grids,
            pass_through,
            compression,
            half,
        } => {
            let compression = compression.into();
            let opts = nimbus::convert::ConvertOptions {
                names: grids,
                write: WriteOptions { compression, half },
                pass_through,
            };
            let r = nimbus::convert::convert(&input, &output, &opts).with_context(|| {
                format!("cannot convert {} to {}", input.display(), output.display())
            })?;
            for (name, ty) in &r.skipped {
                eprintln!(
                    "nimbus: warning: skipped grid '{name}' of type {ty} (nimbus converts float and vec3s grids; --pass-through copies the others unchanged)"
                );
            }
            eprintln!(
                "wrote {} converted grid(s), {} passed through and {} file metadata entr{} to {}",
                r.written.len(),
                r.passed_through.len(),
                r.file_metadata,
                if r.file_metadata == 1 { "y" } else { "ies" },
                output.display()
            );
        }
        Command::Render(args) => {
            if std::env::var_os("NIMBUS_TEST_PANIC").is_some() {
                panic!("NIMBUS_TEST_PANIC is set");
            }
            let ctx = || format!("cannot render {}", args.input.display());
            let job = args.job().with_context(ctx)?;
            if let Some(n) = args.threads.filter(|&n| n > 0) {
                // The same bound for OpenVDB's (TBB's) threads as for rayon's.
                nimbus::vdb::set_max_threads(n).with_context(ctx)?;
            }
            let report = job.run(&mut nimbus::scene::Loader::new(), &cli::progress::Bars::default()).with_context(ctx)?;
            let files: Vec<String> = report.written.iter().map(|p| p.display().to_string()).collect();
            eprintln!(
                "rendered {}x{} (step {}, shadow step {} world units) to {}",
                report.size.0,
                report.size.1,
                cli::render::sig4(report.step),
                cli::render::sig4(report.shadow_step),
                files.join(" and ")
            );
            eprintln!("exr: written in {:.3} s", report.exr_write_seconds);
            if let Some(d) = &report.deep {
                eprintln!(
                    "deep: {} samples, {} bytes ({:.2} MiB), written in {:.3} s (tolerance {}) to {}",
                    d.samples,
                    d.bytes,
                    d.bytes as f64 / (1024.0 * 1024.0),
                    d.write_seconds,
                    d.tolerance,
                    d.path.display()
                );
            }
            for l in &report.lighting {
                eprintln!(
                    "lighting: light {} {}: {:.2} MiB, built in {:.3} s",
                    l.light + 1,
                    l.strategy,
                    l.bytes as f64 / (1024.0 * 1024.0),
                    l.build_seconds
                );
            }
        }
        Command::Mesh2ls {
            input,
            output,
            voxel_size,
            dim,
            ext_band,
            int_band,
            engine,
            sign,
            name,
            compression,
        } => {
            let voxel = match (voxel_size, dim) {
                (Some(h), _) => VoxelSizing::Size(h),
                (None, Some(n)) => VoxelSizing::LongestAxis(n),
                (None, None) => unreachable!("clap requires --voxel-size or --dim"),
            };
            let opts = Mesh2LsOptions {
                voxel,
                ext_band,
                int_band,
                engine: engine.into(),
                sign: sign.map(Into::into),
                name,
            };
            let write = WriteOptions { compression: compression.into(), half: false };
            let r = commands::mesh2ls(&input, &output, &opts, write)
                .with_context(|| format!("mesh2ls {} -> {}", input.display(), output.display()))?;
            for w in &r.warnings {
                eprintln!("nimbus: warning: {}: {w}", input.display());
            }
            eprintln!(
                "wrote level set of {} triangles (voxel size {}, {} active voxels) to {}",
                r.triangles,
                r.voxel_size,
                r.active_voxels,
                output.display()
            );
            // Which paths the open-mesh signs took (for benchmarks; see docs/BENCHMARKS.md).
            if std::env::var_os("NIMBUS_SIGN_COUNTS").is_some() {
                eprintln!("{:?}", nimbus::levelset::open_sign_counts());
            }
        }
        Command::Csg {
            op,
            a,
            b,
            output,
            engine,
            grid,
            compression,
        } => {
            let op = match op {
                CsgArg::Union => CsgOp::Union,
                CsgArg::Intersection => CsgOp::Intersection,
                CsgArg::Difference => CsgOp::Difference,
            };
            let write = WriteOptions { compression: compression.into(), half: false };
            let r = commands::csg_files(&a, &b, &output, op, engine.into(), grid.as_deref(), write)
                .with_context(|| {
                    format!(
                        "csg {} {} -> {}",
                        a.display(),
                        b.display(),
                        output.display()
                    )
                })?;
            eprintln!(
                "wrote grid {:?} (voxel size {}, {} active voxels) to {}",
                r.grid,
                r.voxel_size,
                r.active_voxels,
                output.display()
            );
        }
        Command::Diff {
            a,
            b,
            grids,
            tolerance,
            transform_tolerance,
            resample,
            ignore,
            diff_grid,
            json,
        } => {
            for (what, v) in [("--tolerance", tolerance), ("--transform-tolerance", transform_tolerance)] {
                if !(v.is_finite() && v >= 0.0) {
                    anyhow::bail!("{what} {v} must be a finite number >= 0 (e.g. 0 or 1e-6)");
                }
            }
            let ignored = ignore
                .iter()
                .map(|c| {
                    commands::Category::parse(c).ok_or_else(|| {
                        let all: Vec<&str> = commands::Category::ALL.iter().map(|c| c.as_str()).collect();
                        anyhow::anyhow!("--ignore {c:?} is not a category (use one of {})", all.join(", "))
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            let opts = commands::DiffOptions { grids, tolerance, transform_tolerance, resample, diff_grid };
            let mut r = commands::diff_files(&a, &b, &opts)
                .with_context(|| format!("diff {} {}", a.display(), b.display()))?;
            r.ignored = ignored;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{}", r.to_text());
            }
            let failing = r.failing();
            if !failing.is_empty() {
                let names: Vec<&str> = failing.iter().map(|c| c.as_str()).collect();
                eprintln!("nimbus: the files differ in: {}", names.join(", "));
                return Ok(1);
            }
        }
        Command::Tradeoff(args) => {
            let opts = args.options();
            let ctx = || format!("tradeoff {}", opts.scene.display());
            if let Some(n) = opts.threads.filter(|&n| n > 0) {
                nimbus::vdb::set_max_threads(n).with_context(ctx)?;
            }
            let heap = cli::alloc::is_counting().then_some(&cli::alloc::Meter as &dyn nimbus::tradeoff::HeapMeter);
            let mut rep = nimbus::tradeoff::run(&opts, &cli::progress::Bars::default(), heap).with_context(ctx)?;
            let png = opts.out_dir.join("tradeoff.png");
            cli::plot::write_png(&rep, &png).with_context(ctx)?;
            rep.written.push(png);
            print!("{}", nimbus::tradeoff::report::summary(&rep));
        }
        Command::Model { scene, output, voxel_size, resolution, max_memory, engine } => {
            let ctx = || format!("cannot model {}", scene.display());
            let mut spec = nimbus::scene::SceneSpec::load(&scene).with_context(ctx)?;
            for m in spec.volumes.iter_mut().filter_map(|v| v.model.as_mut()) {
                if voxel_size.is_some() || resolution.is_some() {
                    (m.voxel_size, m.resolution) = (voxel_size, resolution);
                }
                if max_memory.is_some() {
                    m.max_memory_mib = max_memory;
                }
            }
            let engine = match engine {
                EngineArg::Native => nimbus::scene::build::SplatEngine::Native,
                EngineArg::Openvdb => nimbus::scene::build::SplatEngine::OpenVdb,
            };
            let modeled = nimbus::scene::build::model_volumes_with(&spec, engine, &cli::progress::Bars::default()).with_context(ctx)?;
            let (grids, reports): (Vec<_>, Vec<_>) = modeled.into_iter().unzip();
            nimbus::vdb::write_file(&output, &grids, WriteOptions::default()).with_context(ctx)?;
            for (g, r) in grids.iter().zip(&reports) {
                let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
                eprintln!(
                    "grid '{}': {} primitive(s), {} culled, voxel size {:.4e}, {} of {} candidate blocks allocated, {:.2} MiB of a {:.2} MiB dense domain",
                    g.name, r.primitives, r.culled, r.voxel_size, r.allocated_blocks, r.candidate_blocks, mib(r.allocated_bytes), mib(r.dense_bytes)
                );
            }
            eprintln!("wrote {} grid(s) to {}", grids.len(), output.display());
        }
        Command::Demo { out } => {
            let summary = nimbus::demo::run(&out, &cli::progress::Bars::default()).context("demo failed")?;
            println!("{summary}");
        }
    }
    Ok(0)
}
