//! Figures (plotters, PNG and SVG): closed-loop states x_i(t), inputs u(t),
//! the phase portrait of a 2-D system with trajectories and V level sets,
//! and training curves.
//!
//! The PNG backend draws text with an embedded font (DejaVu Sans, see
//! `assets/fonts/`), registered with plotters' `ab_glyph` feature, so no
//! system fonts are needed; SVG files carry text as `<text>` elements.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{anyhow, Context as _};
use frontend::closed_loop::Run;
use plotters::coord::Shift;
use plotters::prelude::*;

const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
const SIZE: (u32, u32) = (960, 640);

/// Register the embedded font for the bitmap backend (idempotent).
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [
            FontStyle::Normal,
            FontStyle::Bold,
            FontStyle::Italic,
            FontStyle::Oblique,
        ] {
            // the bytes are a valid TTF (checked by the tests); ignore a double registration
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e:?}")
}

/// A plottable drawing routine over any backend (plotters' backends are
/// distinct types, so figures are written against this trait).
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static;
}

fn write_figure<F: Figure>(stem: &Path, fig: &F) -> anyhow::Result<Vec<PathBuf>> {
    register_fonts();
    if let Some(dir) = stem.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    // Hidden temp names in the same folder, fsynced before the rename, so a
    // killed run leaves no torn figure (plotters writes in place).
    // (The backends pick the format from the extension, hence the suffix.)
    let tmp_png = PathBuf::from(format!("{}.png", koopcert_io::temp_path(&png)?.display()));
    let tmp_svg = PathBuf::from(format!("{}.svg", koopcert_io::temp_path(&svg)?.display()));
    {
        let root = BitMapBackend::new(&tmp_png, SIZE).into_drawing_area();
        fig.draw(root.clone())?;
        root.present().map_err(err)?;
    }
    {
        let root = SVGBackend::new(&tmp_svg, SIZE).into_drawing_area();
        fig.draw(root.clone())?;
        root.present().map_err(err)?;
    }
    koopcert_io::commit(&tmp_png, &png)?;
    koopcert_io::commit(&tmp_svg, &svg)?;
    Ok(vec![png, svg])
}

fn range_of<'a>(vals: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &v in vals {
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// Time series of one quantity per panel: `series[p][r]` is run r's curve in panel p.
struct TimeSeries<'a> {
    title: String,
    panel_names: Vec<String>,
    runs: &'a [Run],
    /// (panel, run) → values aligned with `times(run)`
    value: fn(&Run, usize) -> Vec<(f64, f64)>,
}

impl Figure for TimeSeries<'_> {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(&self.title, ("sans-serif", 22)).map_err(err)?;
        let panels = root.split_evenly((self.panel_names.len(), 1));
        for (p, (area, name)) in panels.iter().zip(&self.panel_names).enumerate() {
            let curves: Vec<Vec<(f64, f64)>> =
                self.runs.iter().map(|r| (self.value)(r, p)).collect();
            let (t0, t1) = range_of(curves.iter().flatten().map(|(t, _)| t));
            let (y0, y1) = range_of(curves.iter().flatten().map(|(_, y)| y));
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(36)
                .y_label_area_size(64)
                .build_cartesian_2d(t0.max(0.0)..t1, y0..y1)
                .map_err(err)?;
            chart
                .configure_mesh()
                .light_line_style(RGBColor(238, 238, 238))
                .x_desc("time t [s]")
                .y_desc(name.as_str())
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 15))
                .draw()
                .map_err(err)?;
            for (r, c) in curves.iter().enumerate() {
                let color = Palette99::pick(r).to_rgba();
                let x0: Vec<String> = self.runs[r].x[0]
                    .iter()
                    .map(|v| format!("{v:.2}"))
                    .collect();
                chart
                    .draw_series(LineSeries::new(c.iter().copied(), color.stroke_width(2)))
                    .map_err(err)?
                    .label(format!("run {} from [{}]", r + 1, x0.join(", ")))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
            }
            if p == 0 && !self.runs.is_empty() {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 11))
                    .draw()
                    .map_err(err)?;
            }
        }
        Ok(())
    }
}

/// Draw x_i(t), one panel per state, one curve per run; writes `stem.png` and `stem.svg`.
pub fn states_over_time(
    stem: &Path,
    title: &str,
    state_names: &[String],
    runs: &[Run],
) -> anyhow::Result<Vec<PathBuf>> {
    let fig = TimeSeries {
        title: title.to_string(),
        panel_names: state_names.to_vec(),
        runs,
        value: |r, i| r.t.iter().zip(&r.x).map(|(&t, x)| (t, x[i])).collect(),
    };
    write_figure(stem, &fig)
}

/// Draw u_i(t) (zero-order hold, drawn as steps), one panel per input.
pub fn inputs_over_time(
    stem: &Path,
    title: &str,
    input_names: &[String],
    runs: &[Run],
) -> anyhow::Result<Vec<PathBuf>> {
    let fig = TimeSeries {
        title: title.to_string(),
        panel_names: input_names.to_vec(),
        runs,
        value: |r, i| {
            let mut pts = Vec::with_capacity(2 * r.u.len());
            for (k, u) in r.u.iter().enumerate() {
                pts.push((r.t[k], u[i]));
                pts.push((r.t[k + 1], u[i]));
            }
            pts
        },
    };
    write_figure(stem, &fig)
}

/// Marching squares: segments of the level set `{V = level}` on a grid.
fn contour(grid: &[Vec<f64>], xs: &[f64], ys: &[f64], level: f64) -> Vec<[(f64, f64); 2]> {
    let mut segs = Vec::new();
    let lerp = |a: (f64, f64, f64), b: (f64, f64, f64)| -> (f64, f64) {
        let t = if b.2 == a.2 {
            0.5
        } else {
            (level - a.2) / (b.2 - a.2)
        };
        (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
    };
    for i in 0..xs.len() - 1 {
        for j in 0..ys.len() - 1 {
            let c = [
                (xs[i], ys[j], grid[i][j]),
                (xs[i + 1], ys[j], grid[i + 1][j]),
                (xs[i + 1], ys[j + 1], grid[i + 1][j + 1]),
                (xs[i], ys[j + 1], grid[i][j + 1]),
            ];
            let mut pts = Vec::with_capacity(4);
            for e in 0..4 {
                let (a, b) = (c[e], c[(e + 1) % 4]);
                if (a.2 < level) != (b.2 < level) {
                    pts.push(lerp(a, b));
                }
            }
            if pts.len() == 2 {
                segs.push([pts[0], pts[1]]);
            } else if pts.len() == 4 {
                segs.push([pts[0], pts[1]]);
                segs.push([pts[2], pts[3]]);
            }
        }
    }
    segs
}

/// A phase portrait of a 2-D closed loop.
struct Phase<'a> {
    title: String,
    names: [String; 2],
    lb: [f64; 2],
    ub: [f64; 2],
    r_goal: f64,
    runs: &'a [Run],
    xs: Vec<f64>,
    ys: Vec<f64>,
    grid: Vec<Vec<f64>>,
    levels: Vec<f64>,
    /// The certified level c: Ω_c's boundary is drawn.
    roa_level: Option<f64>,
    /// Points where a certificate condition failed (drawn as crosses).
    failures: Vec<[f64; 2]>,
}

impl Figure for Phase<'_> {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(self.lb[0]..self.ub[0], self.lb[1]..self.ub[1])
            .map_err(err)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc(self.names[0].as_str())
            .y_desc(self.names[1].as_str())
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(err)?;
        let grey = RGBColor(120, 120, 120);
        for (k, &level) in self.levels.iter().enumerate() {
            let segs = contour(&self.grid, &self.xs, &self.ys, level);
            let ann = chart
                .draw_series(
                    segs.into_iter()
                        .map(|s| PathElement::new(s.to_vec(), grey.stroke_width(1))),
                )
                .map_err(err)?;
            if k == 0 {
                ann.label("level sets of V(Φ(x))").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], grey.stroke_width(1))
                });
            }
        }
        if let Some(c) = self.roa_level {
            let blue = RGBColor(20, 60, 200);
            let segs = contour(&self.grid, &self.xs, &self.ys, c);
            chart
                .draw_series(
                    segs.into_iter()
                        .map(|s| PathElement::new(s.to_vec(), blue.stroke_width(3))),
                )
                .map_err(err)?
                .label(format!("certified ROA boundary W = {c:.3e}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], blue.stroke_width(3))
                });
        }
        for (r, run) in self.runs.iter().enumerate() {
            let color = Palette99::pick(r).to_rgba();
            let ann = chart
                .draw_series(LineSeries::new(
                    run.x.iter().map(|x| (x[0], x[1])),
                    color.stroke_width(2),
                ))
                .map_err(err)?;
            if r == 0 {
                ann.label("closed-loop trajectories").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
            }
        }
        let starts = chart
            .draw_series(
                self.runs
                    .iter()
                    .map(|run| Circle::new((run.x[0][0], run.x[0][1]), 4, BLACK.filled())),
            )
            .map_err(err)?;
        starts
            .label("initial states")
            .legend(|(x, y)| Circle::new((x + 9, y), 4, BLACK.filled()));
        if !self.failures.is_empty() {
            let magenta = RGBColor(200, 0, 160);
            chart
                .draw_series(
                    self.failures
                        .iter()
                        .map(|p| Cross::new((p[0], p[1]), 5, magenta.stroke_width(2))),
                )
                .map_err(err)?
                .label(format!("counterexamples ({})", self.failures.len()))
                .legend(move |(x, y)| Cross::new((x + 9, y), 5, magenta.stroke_width(2)));
        }
        let ring: Vec<(f64, f64)> = (0..=64)
            .map(|k| {
                let a = k as f64 / 64.0 * std::f64::consts::TAU;
                (self.r_goal * a.cos(), self.r_goal * a.sin())
            })
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(ring, RED.stroke_width(2))))
            .map_err(err)?
            .label(format!("goal ball ‖x‖ < {}", self.r_goal))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// Phase portrait of a 2-D system: trajectories, initial states, the goal
/// ball and level sets of `v` (evaluated on a 121×121 grid over the box),
/// and the points where a certificate condition failed (`failures`).
#[allow(clippy::too_many_arguments)]
pub fn phase_portrait(
    stem: &Path,
    title: &str,
    names: &[String],
    lb: &[f64],
    ub: &[f64],
    r_goal: f64,
    runs: &[Run],
    v: &dyn Fn(&[f64]) -> f64,
    roa_level: Option<f64>,
    failures: &[Vec<f64>],
) -> anyhow::Result<Vec<PathBuf>> {
    anyhow::ensure!(
        names.len() == 2 && lb.len() == 2 && ub.len() == 2,
        "a phase portrait needs n = 2"
    );
    const G: usize = 121;
    let axis = |i: usize| -> Vec<f64> {
        (0..G)
            .map(|k| lb[i] + (ub[i] - lb[i]) * k as f64 / (G - 1) as f64)
            .collect()
    };
    let (xs, ys) = (axis(0), axis(1));
    let grid: Vec<Vec<f64>> = xs
        .iter()
        .map(|&x| ys.iter().map(|&y| v(&[x, y])).collect())
        .collect();
    // levels: quantiles of V over the grid (geometric spacing near the origin)
    let mut vals: Vec<f64> = grid
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    vals.sort_by(f64::total_cmp);
    let levels: Vec<f64> = if vals.is_empty() {
        Vec::new()
    } else {
        [0.01, 0.03, 0.07, 0.15, 0.3, 0.5, 0.7, 0.9]
            .iter()
            .map(|q| vals[((vals.len() - 1) as f64 * q) as usize])
            .collect()
    };
    let fig = Phase {
        title: title.to_string(),
        names: [names[0].clone(), names[1].clone()],
        lb: [lb[0], lb[1]],
        ub: [ub[0], ub[1]],
        r_goal,
        runs,
        xs,
        ys,
        grid,
        levels,
        roa_level,
        failures: failures
            .iter()
            .filter(|p| p.len() == 2)
            .map(|p| [p[0], p[1]])
            .collect(),
    };
    write_figure(stem, &fig)
}

/// Training curves: every loss term of the history on a log scale.
struct Curves {
    title: String,
    series: Vec<(String, Vec<(f64, f64)>)>,
}

impl Figure for Curves {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err)?;
        let pos: Vec<f64> = self
            .series
            .iter()
            .flat_map(|(_, s)| s.iter().map(|p| p.1))
            .filter(|v| *v > 0.0 && v.is_finite())
            .collect();
        let lo = pos.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = pos.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() {
            (lo * 0.8, hi * 1.25)
        } else {
            (1e-6, 1.0)
        };
        let (e0, e1) = range_of(self.series.iter().flat_map(|(_, s)| s.iter().map(|p| &p.0)));
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(e0.max(0.0)..e1, (lo..hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc("epoch")
            .y_desc("loss (log scale)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(err)?;
        for (k, (name, pts)) in self.series.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    pts.iter().copied().filter(|p| p.1 > 0.0),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// History entries that are diagnostics, not losses (their scale would
/// squash the loss curves): EDMD rank and condition number.
const NOT_LOSSES: [&str; 2] = ["edmd_condition", "edmd_rank"];

/// Training curves from a model's history (one line per loss term).
pub fn training_curves(
    stem: &Path,
    title: &str,
    history: &[symbolic::model::EpochRecord],
) -> anyhow::Result<Vec<PathBuf>> {
    let mut names: Vec<String> = history
        .iter()
        .flat_map(|e| e.losses.keys().cloned())
        .filter(|n| !NOT_LOSSES.contains(&n.as_str()))
        .collect();
    names.sort();
    names.dedup();
    let series = names
        .into_iter()
        .map(|n| {
            let pts = history
                .iter()
                .filter_map(|e| e.losses.get(&n).map(|&v| (e.epoch as f64, v)))
                .collect();
            (n, pts)
        })
        .collect();
    write_figure(
        stem,
        &Curves {
            title: title.to_string(),
            series,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contour_of_a_paraboloid_is_a_circle() {
        let xs: Vec<f64> = (0..41).map(|k| -1.0 + k as f64 / 20.0).collect();
        let grid: Vec<Vec<f64>> = xs
            .iter()
            .map(|x| xs.iter().map(|y| x * x + y * y).collect())
            .collect();
        let segs = contour(&grid, &xs, &xs, 0.25);
        assert!(segs.len() > 20);
        for s in segs {
            for (x, y) in s {
                let r = (x * x + y * y).sqrt();
                assert!((r - 0.5).abs() < 0.01, "point at radius {r}");
            }
        }
    }

    #[test]
    fn embedded_font_is_a_valid_ttf() {
        assert!(plotters::style::register_font("koopcert-test", FontStyle::Normal, FONT).is_ok());
    }
}
