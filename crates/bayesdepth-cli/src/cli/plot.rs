//! PNG line charts for `eval --plots`, drawn with plotters (bitmap backend) in DejaVu Sans,
//! which the `dejavu` crate builds into the binary: no font file is looked up at run time.
//! Ticks carry as many decimals as their spacing needs, axes are titled with their units,
//! and every series, the ideal curves included, is named in a legend.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};
use bayesdepth_eval::io::png;
use plotters::prelude::*;

use super::common;
use super::eval::Row;

pub type Rgb = [u8; 3];
pub const PALETTE: [Rgb; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
    [140, 86, 75],
    [227, 119, 194],
];
const GREY: Rgb = [140, 140, 140];

/// One curve of a chart.
pub struct Series {
    pub name: String,
    pub color: Rgb,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// A line chart.
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub series: Vec<Series>,
    /// Where the legend goes (where the curves leave room).
    pub legend: SeriesLabelPosition,
    /// The x values are counts (M, N): ticks without decimals.
    pub x_counts: bool,
}

/// Registers DejaVu Sans as plotters' "sans-serif" once.
fn font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the built-in DejaVu Sans font did not load"))
    }
}

/// Decimals that tell ticks `step` apart (0.005 apart: 3).
fn decimals(step: f64) -> usize {
    if !(step.is_finite() && step > 0.0) {
        return 2;
    }
    (-step.log10()).ceil().clamp(0.0, 8.0) as usize
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

impl Chart {
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, plotters::coord::Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing `{}`: {e}", self.title);
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(self.x.0..self.x.1, self.y.0..self.y.1)
            .map_err(e)?;
        // About 6 ticks per axis; plotters picks round values, the decimals follow their step.
        let (xd, yd) = (
            if self.x_counts {
                0
            } else {
                decimals((self.x.1 - self.x.0) / 6.0)
            },
            decimals((self.y.1 - self.y.0) / 6.0),
        );
        // Counts get at most one tick per unit, so that no two ticks round to one label.
        let x_ticks = if self.x_counts {
            ((self.x.1 - self.x.0).floor() as usize + 1).clamp(2, 7)
        } else {
            7
        };
        chart
            .configure_mesh()
            .x_labels(x_ticks)
            .y_labels(7)
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .x_label_formatter(&|v| format!("{v:.xd$}"))
            .y_label_formatter(&|v| format!("{v:.yd$}"))
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(RGBColor(238, 238, 238))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(e)?;
        for s in &self.series {
            let color = rgb(s.color);
            let style = color.stroke_width(2);
            let drawn = if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(s.points.iter().copied(), 7, 5, style))
                    .map_err(e)?
            } else {
                chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), style))
                    .map_err(e)?
            };
            drawn.label(&s.name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2))
            });
            // A short series (values against M) gets its points marked too.
            if s.points.len() <= 16 {
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(e)?;
            }
        }
        chart
            .configure_series_labels()
            .position(self.legend.clone())
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(190, 190, 190))
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(e)?;
        Ok(())
    }
}

/// Renders charts side by side into one PNG (all or nothing).
pub fn save(path: &Path, charts: &[Chart]) -> Result<()> {
    font()?;
    let (cw, ch) = (480u32, 380u32);
    let (w, h) = (cw * charts.len() as u32, ch);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let areas = root.split_evenly((1, charts.len()));
        for (area, chart) in areas.iter().zip(charts) {
            chart.draw(area)?;
        }
        root.present()
            .map_err(|e| anyhow!("drawing `{}`: {e}", path.display()))?;
    }
    let bytes = png::encode_rgb(
        w,
        h,
        &buf,
        &[(
            "bayesdepth.plot",
            charts
                .iter()
                .map(|c| c.title.clone())
                .collect::<Vec<_>>()
                .join("; "),
        )],
    )?;
    common::write_all_or_nothing(&[(path.to_path_buf(), bytes)])
        .with_context(|| format!("writing plot `{}`", path.display()))
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return (lo.min(0.0), lo.max(0.0) + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// calibration.png, sparsification.png and, with several M, metrics_vs_m.png.
pub fn write_eval_plots(dir: &Path, rows: &[Row]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let color = |k: usize| PALETTE[k % PALETTE.len()];
    let mut calib = vec![Series {
        name: "ideal (observed = expected)".into(),
        color: GREY,
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        dashed: true,
    }];
    for (k, r) in rows.iter().enumerate() {
        let u = &r.uncertainty;
        calib.push(Series {
            name: format!("M = {}", r.samples),
            color: color(k),
            points: u
                .alphas
                .iter()
                .zip(&u.coverage)
                .map(|(a, c)| (1.0 - a, *c))
                .collect(),
            dashed: false,
        });
    }
    let name = &rows[0].model;
    save(
        &dir.join("calibration.png"),
        &[Chart {
            title: format!("Calibration, {name}"),
            x_label: "expected coverage of the central interval, 1 - alpha".into(),
            y_label: "observed coverage (fraction of pixels)".into(),
            x: (0.0, 1.0),
            y: (0.0, 1.0),
            series: calib,
            legend: SeriesLabelPosition::LowerRight,
            x_counts: false,
        }],
    )?;
    let last = rows.last().map(|r| &r.uncertainty).context("no rows")?;
    let spars = vec![
        Series {
            name: "removing the largest predicted sigma first".into(),
            color: color(0),
            points: last
                .fractions
                .iter()
                .copied()
                .zip(last.sparsification.iter().copied())
                .collect(),
            dashed: false,
        },
        Series {
            name: "oracle: the largest true error first".into(),
            color: color(1),
            points: last
                .fractions
                .iter()
                .copied()
                .zip(last.oracle.iter().copied())
                .collect(),
            dashed: true,
        },
    ];
    let y = bounds(last.sparsification.iter().chain(&last.oracle).copied());
    save(
        &dir.join("sparsification.png"),
        &[Chart {
            title: format!(
                "Sparsification, {name}, M = {}",
                rows.last().map_or(0, |r| r.samples)
            ),
            x_label: "fraction of pixels removed".into(),
            y_label: "RMSE of the rest / RMSE of all pixels".into(),
            x: (0.0, 1.0),
            y: (0.0, y.1.max(1.0)),
            series: spars,
            legend: SeriesLabelPosition::LowerLeft,
            x_counts: false,
        }],
    )?;
    if rows.len() > 1 {
        let points = rows.iter().map(MetricsAt::of_row).collect();
        save(
            &dir.join("metrics_vs_m.png"),
            &against_samples(
                ("passes M", "M"),
                &format!(", {name}"),
                &[(name.clone(), points)],
            ),
        )?;
    }
    Ok(())
}

/// The metrics that the charts against M (or N) show, at one number of samples.
#[derive(Clone, Copy, Debug)]
pub struct MetricsAt {
    pub samples: f64,
    pub abs_rel: f64,
    pub auce: f64,
    pub ause: f64,
}

impl MetricsAt {
    fn of_row(r: &Row) -> Self {
        Self {
            samples: f64::from(r.samples),
            abs_rel: r.depth.abs_rel,
            auce: r.uncertainty.auce,
            ause: r.uncertainty.ause_rmse,
        }
    }
}

/// Abs Rel, AUCE and AUSE against the number of samples, one series per named model. `x` is
/// the axis title and the symbol the chart titles use (`("passes M", "M")`).
pub fn against_samples(
    x: (&str, &str),
    title_suffix: &str,
    models: &[(String, Vec<MetricsAt>)],
) -> Vec<Chart> {
    let (x_label, x_symbol) = x;
    let x_max = models
        .iter()
        .flat_map(|(_, pts)| pts.iter().map(|p| p.samples))
        .fold(1.0, f64::max);
    let chart = |title: &str, y_label: &str, f: fn(&MetricsAt) -> f64| {
        let series: Vec<Series> = models
            .iter()
            .enumerate()
            .map(|(k, (name, pts))| Series {
                name: name.clone(),
                color: PALETTE[k % PALETTE.len()],
                points: pts.iter().map(|p| (p.samples, f(p))).collect(),
                dashed: k >= PALETTE.len(),
            })
            .collect();
        Chart {
            title: format!("{title} against {x_symbol}{title_suffix}"),
            x_label: x_label.into(),
            y_label: y_label.into(),
            // Room on the right for the legend, clear of the curves.
            x: (0.0, x_max * 1.5),
            y: bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.1))),
            series,
            legend: SeriesLabelPosition::UpperRight,
            x_counts: true,
        }
    };
    vec![
        chart("Abs Rel", "Abs Rel (mean |d - gt| / gt)", |p| p.abs_rel),
        chart("AUCE", "AUCE (area, calibration error)", |p| p.auce),
        chart("AUSE", "AUSE of RMSE", |p| p.ause),
    ]
}
