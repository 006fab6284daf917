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
        /// Output .vdb file (written atomically).
        output: PathBuf,
        /// Grid to convert (repeatable); default: all float and vec3s grids.
        #[arg(long = "grid", value_name = "NAME")]
        grids: Vec<String>,
        /// File compression.
        #[arg(long, value_enum, default_value_t = CompressionArg::Zip)]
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
        /// Name of the output grid.
        #[arg(long, default_value = "ls")]
        name: String,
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
    },
    /// Compare two float grids voxel by voxel; exits 1 when max |A-B| > tolerance.
    Diff {
        /// Reference .vdb.
        a: PathBuf,
        /// Compared .vdb (resampled onto A's transform if it differs).
        b: PathBuf,
        /// Grid to compare in each file (default: the first level set).
        #[arg(long)]
        grid: Option<String>,
        /// Largest accepted absolute difference (world units).
        #[arg(long, default_value_t = 0.0)]
        tolerance: f64,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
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
    None,
    Zip,
    Blosc,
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
            compression,
            half,
        } => {
            let compression = match compression {
                CompressionArg::None => Compression::None,
                CompressionArg::Zip => Compression::Zip,
                CompressionArg::Blosc => Compression::Blosc,
            };
            let r = nimbus::convert::convert(
                &input,
                &output,
                &grids,
                WriteOptions { compression, half },
            )
            .with_context(|| {
                format!("cannot convert {} to {}", input.display(), output.display())
            })?;
            for (name, ty) in &r.skipped {
                eprintln!(
                    "nimbus: warning: skipped grid '{name}' of type {ty} (nimbus converts float and vec3s grids)"
                );
            }
            eprintln!("wrote {} grid(s) to {}", r.written.len(), output.display());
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
            name,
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
                name,
            };
            let r = commands::mesh2ls(&input, &output, &opts)
                .with_context(|| format!("mesh2ls {} -> {}", input.display(), output.display()))?;
            eprintln!(
                "wrote level set of {} triangles (voxel size {}, {} active voxels) to {}",
                r.triangles,
                r.voxel_size,
                r.active_voxels,
                output.display()
            );
        }
        Command::Csg {
            op,
            a,
            b,
            output,
            engine,
            grid,
        } => {
            let op = match op {
                CsgArg::Union => CsgOp::Union,
                CsgArg::Intersection => CsgOp::Intersection,
                CsgArg::Difference => CsgOp::Difference,
            };
            let r = commands::csg_files(&a, &b, &output, op, engine.into(), grid.as_deref())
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
            grid,
            tolerance,
            json,
        } => {
            let r = commands::diff_files(&a, &b, grid.as_deref())
                .with_context(|| format!("diff {} {}", a.display(), b.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{}", r.to_text());
            }
            if !r.within(tolerance) {
                eprintln!(
                    "nimbus: max |A-B| {:e} exceeds tolerance {:e}",
                    r.max_abs, tolerance
                );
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
        Command::Demo { out } => {
            let summary = nimbus::demo::run(&out, &cli::progress::Bars::default()).context("demo failed")?;
            println!("{summary}");
        }
    }
    Ok(0)
}
