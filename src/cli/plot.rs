//! The sweep's plot: RGB RMSE against render time, log–log, one colour per knob, the Pareto front
//! as a line, the baseline ringed and the `--target-rmse` level dashed. Drawn with `plotters` into
//! an RGB buffer and written as PNG (atomically).
//!
//! Binary side: the library's `tradeoff` writes the tables; this draws the picture.
//!
//! Text uses DejaVu Sans from Debian's `fonts-dejavu-core` (`make deps` installs it).

use nimbus::tradeoff::TradeoffReport;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Where the label font is read from.
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
const SIZE: (u32, u32) = (960, 640);

/// Register the label font with plotters once per process.
fn font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let bytes = std::fs::read(FONT_PATH)
            .map_err(|e| format!("cannot read the font {FONT_PATH} ({e}); install Debian's fonts-dejavu-core"))?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{FONT_PATH} is not a usable TrueType font"))
    })
    .clone()
}

/// Colour of the `i`-th knob (a qualitative palette).
fn knob_colour(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(0, 0, 0),
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
    ];
    P[i % P.len()]
}

/// Log-axis range covering `v` with some margin (positive values only).
fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.filter(|x| *x > 0.0 && x.is_finite()).fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    let (lo, hi) = if hi / lo < 4.0 { (lo / 2.0, hi * 2.0) } else { (lo, hi) };
    (lo / 1.4, hi * 1.4)
}

fn draw<'b>(rep: &TradeoffReport, buf: &'b mut [u8]) -> Result<(), Box<dyn std::error::Error + 'b>> {
    let root = BitMapBackend::with_buffer(buf, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (x0, x1) = log_range(rep.rows.iter().map(|r| r.seconds));
    let (y0, y1) = log_range(rep.rows.iter().map(|r| r.error.rmse).chain(rep.target_rmse));
    let title = format!(
        "{}: RGB RMSE vs render time ({}x{})",
        rep.scene.file_name().map_or_else(|| rep.scene.display().to_string(), |n| n.to_string_lossy().into_owned()),
        rep.res[0],
        rep.res[1]
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(72)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("render time (s)")
        .y_desc("RMSE against the reference")
        .x_label_formatter(&|x| format!("{x:.3}"))
        .y_label_formatter(&|y| format!("{y:.1e}"))
        .label_style(("sans-serif", 14))
        .draw()?;

    let front: Vec<(f64, f64)> = {
        let mut f: Vec<(f64, f64)> = rep.rows.iter().filter(|r| r.pareto).map(|r| (r.seconds, r.error.rmse)).collect();
        f.sort_by(|a, b| a.0.total_cmp(&b.0));
        f
    };
    chart
        .draw_series(LineSeries::new(front.iter().copied(), ShapeStyle::from(&RGBColor(120, 120, 120)).stroke_width(2)))?
        .label("Pareto front")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(120, 120, 120).stroke_width(2)));

    if let Some(t) = rep.target_rmse {
        let dashes = (0..40).map(|k| {
            let a = x0 * (x1 / x0).powf(k as f64 / 40.0);
            let b = x0 * (x1 / x0).powf((k as f64 + 0.5) / 40.0);
            PathElement::new(vec![(a, t), (b, t)], RED.stroke_width(1))
        });
        chart.draw_series(dashes)?.label("target RMSE").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
    }

    let mut knobs: Vec<&str> = Vec::new();
    for r in &rep.rows {
        if !knobs.contains(&r.knob) {
            knobs.push(r.knob);
        }
    }
    for (ki, knob) in knobs.iter().enumerate() {
        let c = knob_colour(ki);
        let pts: Vec<(f64, f64, bool)> =
            rep.rows.iter().filter(|r| r.knob == *knob).map(|r| (r.seconds, r.error.rmse, r.pareto)).collect();
        chart
            .draw_series(pts.iter().map(|&(x, y, p)| Circle::new((x, y), if p { 6 } else { 4 }, c.filled())))?
            .label(*knob)
            .legend(move |(x, y)| Circle::new((x + 9, y), 4, c.filled()));
        // Value labels next to the points.
        chart.draw_series(rep.rows.iter().filter(|r| r.knob == *knob && r.knob != "baseline").map(|r| {
            EmptyElement::at((r.seconds, r.error.rmse))
                + Text::new(r.value.clone(), (7, -14), ("sans-serif", 12).into_font().color(&c))
        }))?;
    }
    if let Some(b) = rep.rows.first() {
        chart.draw_series(std::iter::once(Circle::new((b.seconds, b.error.rmse), 10, BLACK.stroke_width(2))))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Draw the sweep's plot and write it to `path` as an 8-bit RGB PNG.
pub fn write_png(rep: &TradeoffReport, path: &Path) -> anyhow::Result<()> {
    let err = |message: String| anyhow::anyhow!("cannot draw the plot {}: {message}", path.display());
    font().map_err(err)?;
    let mut buf = vec![255u8; (SIZE.0 * SIZE.1 * 3) as usize];
    draw(rep, &mut buf).map_err(|e| err(e.to_string()))?;
    nimbus::output::write_atomic_stream(path, |out| {
        let mut enc = png::Encoder::new(out, SIZE.0, SIZE.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
        w.write_image_data(&buf).map_err(|e| err(e.to_string()))?;
        w.finish().map_err(|e| err(e.to_string()))
    })
}
