//! Small PNG line charts for `eval --plots` and `icp --plots`: axes, ticks, a legend and a
//! built-in 5x7 pixel font, so no font file or plotting library is needed.

use std::path::Path;

use anyhow::{Context, Result};
use bayesdepth_eval::io::png;

use super::common;
use super::eval::Row;

/// 5x7 glyphs, one byte per row (top first), bit 4 is the leftmost pixel.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [31, 2, 4, 2, 1, 17, 14],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        'A' => [14, 17, 17, 31, 17, 17, 17],
        'B' => [30, 17, 17, 30, 17, 17, 30],
        'C' => [14, 17, 16, 16, 16, 17, 14],
        'D' => [28, 18, 17, 17, 17, 18, 28],
        'E' => [31, 16, 16, 30, 16, 16, 31],
        'F' => [31, 16, 16, 30, 16, 16, 16],
        'G' => [14, 17, 16, 23, 17, 17, 15],
        'H' => [17, 17, 17, 31, 17, 17, 17],
        'I' => [14, 4, 4, 4, 4, 4, 14],
        'J' => [7, 2, 2, 2, 2, 18, 12],
        'K' => [17, 18, 20, 24, 20, 18, 17],
        'L' => [16, 16, 16, 16, 16, 16, 31],
        'M' => [17, 27, 21, 21, 17, 17, 17],
        'N' => [17, 17, 25, 21, 19, 17, 17],
        'O' => [14, 17, 17, 17, 17, 17, 14],
        'P' => [30, 17, 17, 30, 16, 16, 16],
        'Q' => [14, 17, 17, 17, 21, 18, 13],
        'R' => [30, 17, 17, 30, 20, 18, 17],
        'S' => [15, 16, 16, 14, 1, 1, 30],
        'T' => [31, 4, 4, 4, 4, 4, 4],
        'U' => [17, 17, 17, 17, 17, 17, 14],
        'V' => [17, 17, 17, 17, 17, 10, 4],
        'W' => [17, 17, 17, 21, 21, 21, 10],
        'X' => [17, 17, 10, 4, 10, 17, 17],
        'Y' => [17, 17, 10, 4, 4, 4, 4],
        'Z' => [31, 1, 2, 4, 8, 16, 31],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        ',' => [0, 0, 0, 0, 12, 4, 8],
        '-' => [0, 0, 0, 31, 0, 0, 0],
        '+' => [0, 4, 4, 31, 4, 4, 0],
        '=' => [0, 0, 31, 0, 31, 0, 0],
        '(' => [2, 4, 8, 8, 8, 4, 2],
        ')' => [8, 4, 2, 2, 2, 4, 8],
        '<' => [2, 4, 8, 16, 8, 4, 2],
        '>' => [8, 4, 2, 1, 2, 4, 8],
        '^' => [4, 10, 17, 0, 0, 0, 0],
        '/' => [1, 1, 2, 4, 8, 16, 16],
        ':' => [0, 12, 12, 0, 12, 12, 0],
        '[' => [14, 8, 8, 8, 8, 8, 14],
        ']' => [14, 2, 2, 2, 2, 2, 14],
        '%' => [24, 25, 2, 4, 8, 19, 3],
        _ => [0; 7],
    }
}

pub type Color = [u8; 3];
pub const PALETTE: [Color; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];
const BLACK: Color = [20, 20, 20];
const GREY: Color = [170, 170, 170];

struct Canvas {
    w: i64,
    h: i64,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(w: u32, h: u32) -> Self {
        Self {
            w: i64::from(w),
            h: i64::from(h),
            rgb: vec![255; (w * h * 3) as usize],
        }
    }

    fn dot(&mut self, x: i64, y: i64, c: Color) {
        if (0..self.w).contains(&x) && (0..self.h).contains(&y) {
            let i = ((y * self.w + x) * 3) as usize;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Color, thick: i64) {
        let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as i64).max(1);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (
                (x0 + t * (x1 - x0)).round() as i64,
                (y0 + t * (y1 - y0)).round() as i64,
            );
            for dx in 0..thick {
                for dy in 0..thick {
                    self.dot(x + dx - thick / 2, y + dy - thick / 2, c);
                }
            }
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, c: Color) {
        for (k, ch) in s.chars().enumerate() {
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..5 {
                    if bits & (16 >> col) != 0 {
                        self.dot(x + k as i64 * 6 + col, y + row as i64, c);
                    }
                }
            }
        }
    }

    fn text_width(s: &str) -> i64 {
        s.chars().count() as i64 * 6
    }
}

/// One curve of a chart.
pub struct Series {
    pub name: String,
    pub color: Color,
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
}

fn tick_text(v: f64) -> String {
    if v.abs() >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

impl Chart {
    fn draw(&self, cv: &mut Canvas, ox: i64, oy: i64, w: i64, h: i64) {
        let (left, right, top, bottom) = (ox + 48, ox + w - 12, oy + 24, oy + h - 34);
        let sx =
            |x: f64| left as f64 + (x - self.x.0) / (self.x.1 - self.x.0) * (right - left) as f64;
        let sy =
            |y: f64| bottom as f64 - (y - self.y.0) / (self.y.1 - self.y.0) * (bottom - top) as f64;
        cv.text(
            ox + (w - Canvas::text_width(&self.title)) / 2,
            oy + 6,
            &self.title,
            BLACK,
        );
        for k in 0..=4 {
            let fx = self.x.0 + (self.x.1 - self.x.0) * f64::from(k) / 4.0;
            let fy = self.y.0 + (self.y.1 - self.y.0) * f64::from(k) / 4.0;
            cv.line(
                (sx(fx), top as f64),
                (sx(fx), bottom as f64),
                [235, 235, 235],
                1,
            );
            cv.line(
                (left as f64, sy(fy)),
                (right as f64, sy(fy)),
                [235, 235, 235],
                1,
            );
            let t = tick_text(fx);
            cv.text(
                sx(fx) as i64 - Canvas::text_width(&t) / 2,
                bottom + 5,
                &t,
                BLACK,
            );
            let t = tick_text(fy);
            cv.text(
                left - 4 - Canvas::text_width(&t),
                sy(fy) as i64 - 3,
                &t,
                BLACK,
            );
        }
        cv.line(
            (left as f64, top as f64),
            (left as f64, bottom as f64),
            BLACK,
            1,
        );
        cv.line(
            (left as f64, bottom as f64),
            (right as f64, bottom as f64),
            BLACK,
            1,
        );
        cv.text(
            left + (right - left - Canvas::text_width(&self.x_label)) / 2,
            bottom + 18,
            &self.x_label,
            BLACK,
        );
        cv.text(ox + 4, top - 14, &self.y_label, BLACK);
        for (k, s) in self.series.iter().enumerate() {
            for (n, pair) in s.points.windows(2).enumerate() {
                if s.dashed && n % 2 == 1 {
                    continue;
                }
                cv.line(
                    (sx(pair[0].0), sy(pair[0].1)),
                    (sx(pair[1].0), sy(pair[1].1)),
                    s.color,
                    2,
                );
            }
            if s.points.len() == 1 {
                let (x, y) = (sx(s.points[0].0), sy(s.points[0].1));
                cv.line((x - 2.0, y), (x + 2.0, y), s.color, 3);
            }
            let ly = top + 4 + k as i64 * 11;
            cv.line(
                ((right - 110) as f64, (ly + 3) as f64),
                ((right - 96) as f64, (ly + 3) as f64),
                s.color,
                2,
            );
            cv.text(right - 92, ly, &s.name, BLACK);
        }
    }
}

/// Renders charts side by side into one PNG.
pub fn save(path: &Path, charts: &[Chart]) -> Result<()> {
    let (cw, ch) = (420i64, 320i64);
    let mut cv = Canvas::new((cw * charts.len() as i64) as u32, ch as u32);
    for (k, c) in charts.iter().enumerate() {
        c.draw(&mut cv, k as i64 * cw, 0, cw, ch);
    }
    let bytes = png::encode_rgb(
        cv.w as u32,
        cv.h as u32,
        &cv.rgb,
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
        name: "ideal".into(),
        color: GREY,
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        dashed: true,
    }];
    for (k, r) in rows.iter().enumerate() {
        let u = &r.uncertainty;
        calib.push(Series {
            name: format!("M={}", r.samples),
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
            title: format!("CALIBRATION, {name}"),
            x_label: "EXPECTED COVERAGE 1-ALPHA".into(),
            y_label: "OBSERVED".into(),
            x: (0.0, 1.0),
            y: (0.0, 1.0),
            series: calib,
        }],
    )?;
    let last = rows.last().map(|r| &r.uncertainty).context("no rows")?;
    let spars = vec![
        Series {
            name: "SIGMA".into(),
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
            name: "ORACLE".into(),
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
                "SPARSIFICATION, {name}, M={}",
                rows.last().map_or(0, |r| r.samples)
            ),
            x_label: "FRACTION REMOVED".into(),
            y_label: "RMSE / FULL RMSE".into(),
            x: (0.0, 1.0),
            y: (0.0, y.1.max(1.0)),
            series: spars,
        }],
    )?;
    if rows.len() > 1 {
        let xs: Vec<f64> = rows.iter().map(|r| f64::from(r.samples)).collect();
        let chart = |title: &str, f: &dyn Fn(&Row) -> f64| {
            let pts: Vec<(f64, f64)> = rows.iter().map(|r| (f64::from(r.samples), f(r))).collect();
            Chart {
                title: title.into(),
                x_label: "M".into(),
                y_label: String::new(),
                x: (0.0, xs.iter().cloned().fold(1.0, f64::max)),
                y: bounds(pts.iter().map(|p| p.1)),
                series: vec![Series {
                    name: name.clone(),
                    color: color(0),
                    points: pts,
                    dashed: false,
                }],
            }
        };
        save(
            &dir.join("metrics_vs_m.png"),
            &[
                chart("ABS REL", &|r| r.depth.abs_rel),
                chart("AUCE", &|r| r.uncertainty.auce),
                chart("AUSE", &|r| r.uncertainty.ause_rmse),
            ],
        )?;
    }
    Ok(())
}
