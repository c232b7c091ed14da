//! SVG figures with plotters: performance profiles, gap distributions, log-log scaling.

use plotters::prelude::*;

use super::aggregate::{loglog_fit, performance_profile};
use super::OpenLoop;
use crate::error::{Error, Result};

const SIZE: (u32, u32) = (720, 480);

fn err<E: std::fmt::Display>(e: E) -> Error {
    Error::Failed(format!("plot: {e}"))
}

/// A chart with linear `f64` axes on an SVG string.
type LinearChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// Draws one solver's curve in its palette colour, with its legend entry.
fn draw_curve(chart: &mut LinearChart<'_, '_>, pts: Vec<(f64, f64)>, idx: usize, label: &str) -> Result<()> {
    let color = Palette99::pick(idx).to_rgba();
    chart
        .draw_series(LineSeries::new(pts, color.stroke_width(2)))
        .map_err(err)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    Ok(())
}

/// Draws the legend box of a chart at `pos`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<()> {
    chart.configure_series_labels().position(pos).background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)
}

/// A step curve through the empirical distribution of `xs` (finite values), from 0 to
/// its final fraction, over `[x0, x1]`.
fn ecdf_steps(xs: &[f64], n_total: usize, x0: f64, x1: f64) -> Vec<(f64, f64)> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = n_total.max(1) as f64;
    let mut pts = vec![(x0, 0.0)];
    for (k, x) in v.iter().enumerate() {
        let x = x.clamp(x0, x1);
        pts.push((x, k as f64 / n));
        pts.push((x, (k + 1) as f64 / n));
    }
    pts.push((x1, v.len() as f64 / n));
    pts
}

/// Dolan-Moré profiles under profile `k`: `rho_s(tau)` against `log2 tau`.
pub(super) fn performance_profiles(ol: &OpenLoop, k: usize) -> Result<String> {
    let ratios = ol.ratios(k);
    let max_r = ratios.iter().flatten().copied().filter(|r| r.is_finite()).fold(1.0, f64::max);
    let x1 = (max_r.log2() * 1.05).max(1.0);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("Performance profile ({})", ol.profiles[k].name), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x1, 0.0..1.02)
            .map_err(err)?;
        chart.configure_mesh().x_desc("log2(time / best time)").y_desc("fraction of instances").draw().map_err(err)?;
        for (s_idx, label) in ol.solvers.iter().enumerate() {
            let col: Vec<f64> = ratios.iter().map(|r| r[s_idx]).collect();
            let mut taus: Vec<f64> = col.iter().copied().filter(|r| r.is_finite()).collect();
            taus.sort_by(f64::total_cmp);
            taus.dedup();
            // Step curve of rho_s(tau): flat between the measured ratios, jumping at each.
            let mut pts = vec![(0.0, 0.0)];
            let mut prev = 0.0;
            for t in taus {
                let rho = performance_profile(&col, t);
                pts.push((t.log2(), prev));
                pts.push((t.log2(), rho));
                prev = rho;
            }
            pts.push((x1, prev));
            draw_curve(&mut chart, pts, s_idx, label)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// Empirical distributions of the gap to the best value (%), one curve per solver.
pub(super) fn gaps(ol: &OpenLoop) -> Result<String> {
    let all: Vec<f64> = ol.cells.iter().flatten().flatten().map(|c| 100.0 * c.gap_best).filter(|g| g.is_finite()).collect();
    let x1 = all.iter().copied().fold(0.0, f64::max).max(1e-6) * 1.05;
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Gap to the best value found", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x1, 0.0..1.02)
            .map_err(err)?;
        chart.configure_mesh().x_desc("gap (%)").y_desc("fraction of instances").draw().map_err(err)?;
        for (s_idx, label) in ol.solvers.iter().enumerate() {
            let g: Vec<f64> = ol.cells.iter().map(|r| r[s_idx].as_ref().map_or(f64::INFINITY, |c| 100.0 * c.gap_best)).collect();
            let pts = ecdf_steps(&g, g.len(), 0.0, x1);
            draw_curve(&mut chart, pts, s_idx, label)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// Whether the instances span more than one size.
pub(super) fn has_scaling(ol: &OpenLoop) -> bool {
    let first = ol.instances.first().map(|i| i.size);
    ol.instances.iter().any(|i| Some(i.size) != first)
}

/// Median time per solve against rollout size, log-log, with each solver's fitted slope.
pub(super) fn scaling(ol: &OpenLoop) -> Result<String> {
    let series: Vec<Vec<(f64, f64)>> = (0..ol.solvers.len()).map(|s| ol.scaling_points(s)).collect();
    let pos = series.iter().flatten().filter(|(x, y)| *x > 0.0 && *y > 0.0);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
    for (x, y) in pos {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if x0.partial_cmp(&x1) != Some(std::cmp::Ordering::Less) {
        (x0, x1) = (1.0, 10.0);
    }
    if y0.partial_cmp(&y1) != Some(std::cmp::Ordering::Less) {
        (y0, y1) = if y0.is_finite() { (y0 / 2.0, y0 * 2.0) } else { (1e-6, 1.0) };
    }
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Time per solve against size", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x0 / 1.5..x1 * 1.5).log_scale(), (y0 / 2.0..y1 * 2.0).log_scale())
            .map_err(err)?;
        chart.configure_mesh().x_desc("materials x volumes x horizon").y_desc("median time (s)").draw().map_err(err)?;
        for (s_idx, (label, pts)) in ol.solvers.iter().zip(&series).enumerate() {
            let color = Palette99::pick(s_idx).to_rgba();
            let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|(x, y)| *x > 0.0 && *y > 0.0).collect();
            let fit = loglog_fit(&pts);
            let name = match fit {
                Some((b, _)) => format!("{label} (slope {b:.2})"),
                None => label.clone(),
            };
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, color.filled())))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
            if let Some((b, a)) = fit {
                let line = [x0, x1].map(|x| (x, 10f64.powf(a + b * x.log10())));
                chart.draw_series(LineSeries::new(line, color.stroke_width(1))).map_err(err)?;
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}
