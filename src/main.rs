//! The `nimbus` command line: parses arguments and calls the library.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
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
    Render(Box<nimbus::render::job::RenderArgs>),
    /// Run the bundled demo and write its outputs to a directory.
    Demo {
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum CompressionArg {
    None,
    Zip,
    Blosc,
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("nimbus: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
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
            let job = nimbus::render::job::RenderJob::from_args(&args)
                .with_context(|| format!("cannot render {}", args.input.display()))?;
            let report = job
                .run()
                .with_context(|| format!("cannot render {}", args.input.display()))?;
            let files: Vec<String> = report.written.iter().map(|p| p.display().to_string()).collect();
            eprintln!(
                "rendered {}x{} (step {:.4}, shadow step {:.4} world units) to {}",
                report.size.0,
                report.size.1,
                report.step,
                report.shadow_step,
                files.join(" and ")
            );
        }
        Command::Demo { out } => {
            let summary = nimbus::demo::run(&out).context("demo failed")?;
            println!("{summary}");
        }
    }
    Ok(())
}
