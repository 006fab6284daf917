//! `nimbus tradeoff`'s flags (binary side).

use nimbus::tradeoff::TradeoffOptions;
use std::path::PathBuf;

/// Arguments of `nimbus tradeoff`.
#[derive(Clone, Debug, clap::Args)]
pub struct TradeoffArgs {
    /// Scene file (.toml, docs/SCENE.md).
    pub scene: PathBuf,
    /// Output directory: cached reference, tradeoff.csv, tradeoff.md, tradeoff.png (created if missing).
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    pub out_dir: PathBuf,
    /// Small sweep with a cheaper reference, at half the scene's resolution unless --res is given.
    #[arg(long)]
    pub quick: bool,
    /// Report the fastest setting whose RGB RMSE is at most this.
    #[arg(long, value_name = "RMSE")]
    pub target_rmse: Option<f64>,
    /// Image size for every render (default: the scene's; halved with --quick).
    #[arg(long, value_name = "WxH", value_parser = super::render::parse_res)]
    pub res: Option<[u32; 2]>,
    /// Rendering threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Renders per setting; the fastest counts.
    #[arg(long, default_value_t = 1)]
    pub repeat: u32,
    /// Render the reference again even if the cached one matches.
    #[arg(long)]
    pub fresh_reference: bool,
}

impl TradeoffArgs {
    /// The library's options.
    pub fn options(&self) -> TradeoffOptions {
        TradeoffOptions {
            scene: self.scene.clone(),
            out_dir: self.out_dir.clone(),
            quick: self.quick,
            target_rmse: self.target_rmse,
            res: self.res,
            threads: self.threads,
            repeat: self.repeat,
            fresh_reference: self.fresh_reference,
        }
    }
}
