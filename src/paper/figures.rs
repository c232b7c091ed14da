//! SVG figures of the paper's experiment (plotters): material passing each station with
//! its price, MPC speed against the constant twin, accumulated value, and the error-bar
//! chart of profit rates.

use std::path::Path;

use plotters::prelude::*;

use super::{Row, Triple};
use crate::error::{Error, Result};
use crate::formulation::Formulation;

/// The line colours of every figure (matplotlib's first six), in series order.
pub(crate) const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// A series of the error-bar chart: label, (mean, sd) of a row, x offset.
type Group = (&'static str, fn(&Row) -> (f64, f64), f64);

fn fig_err(e: impl std::fmt::Display) -> Error {
    Error::invalid("figure", e.to_string())
}

/// Draws named line series `(label, points)` into an SVG written to `path`.
pub(super) fn line_chart(path: &Path, title: &str, x_desc: &str, y_desc: &str, series: &[(String, Vec<(f64, f64)>)]) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let pts = series.iter().flat_map(|(_, p)| p.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (x, y) in pts {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            y0 = y0.min(*y);
            y1 = y1.max(*y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = 0.05 * (y1 - y0).abs().max(1e-9);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))
            .map_err(fig_err)?;
        chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(fig_err)?;
        for (k, (label, p)) in series.iter().enumerate() {
            let c = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(p.iter().copied(), c.stroke_width(2)))
                .map_err(fig_err)?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(fig_err)?;
        root.present().map_err(fig_err)?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}

/// Moving average of `v` over `w` steps (trailing), for readable per-step curves.
pub(super) fn smooth(v: &[f64], w: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len());
    let mut acc = 0.0;
    for (k, x) in v.iter().enumerate() {
        acc += x;
        if k >= w {
            acc -= v[k - w];
        }
        out.push(acc / (k + 1).min(w) as f64);
    }
    out
}

/// The three figures of the first run of `n` materials.
pub fn write_run_figures(f: &Formulation, t: &Triple, out: &Path, n: usize) -> Result<()> {
    let model = f.model();
    let dt = model.dt_s;
    let time = |k: usize| k as f64 * dt;
    // Material in front of each station (load before picking), 30 s average, with price.
    let series: Vec<(String, Vec<(f64, f64)>)> = model
        .belt
        .stations
        .iter()
        .enumerate()
        .map(|(s, st)| {
            let load: Vec<f64> = t.mpc.steps.iter().map(|r| r.loads[s]).collect();
            let label =
                format!("{} ({}, {:.4} $/{})", st.name, model.materials[st.material], model.economics.price[st.material], f.quantity_unit);
            (label, smooth(&load, 30).into_iter().enumerate().map(|(k, v)| (time(k), v)).collect())
        })
        .collect();
    line_chart(
        &out.join(format!("fig_stations_{n}mat.svg")),
        &format!("paper-{n}mat, seed {}: material in front of each station (MPC run, 30 s mean)", t.mpc.seed),
        "time (s)",
        &format!("load ({})", f.quantity_unit),
        &series,
    )?;
    let speed = |l: &crate::control::RunLog| l.steps.iter().map(|s| (time(s.step), s.speed_m_s)).collect::<Vec<_>>();
    line_chart(
        &out.join(format!("fig_speed_{n}mat.svg")),
        &format!("paper-{n}mat, seed {}: belt speed", t.mpc.seed),
        "time (s)",
        "speed (m/s)",
        &[("MPC".into(), speed(&t.mpc)), ("constant twin".into(), speed(&t.twin)), ("best constant".into(), speed(&t.best))],
    )?;
    let acc = |l: &crate::control::RunLog| {
        let mut c = 0.0;
        l.steps
            .iter()
            .map(|s| {
                c += s.value;
                (time(s.step), c)
            })
            .collect::<Vec<_>>()
    };
    line_chart(
        &out.join(format!("fig_value_{n}mat.svg")),
        &format!("paper-{n}mat, seed {}: accumulated value", t.mpc.seed),
        "time (s)",
        "value ($)",
        &[("MPC".into(), acc(&t.mpc)), ("constant twin".into(), acc(&t.twin)), ("best constant".into(), acc(&t.best))]
            .into_iter()
            .chain(t.oracle.as_ref().map(|o| ("oracle MPC (bound)".into(), acc(o))))
            .collect::<Vec<_>>(),
    )
}

/// A chart of the error-bar figures: SVG, `f64` on both axes.
type BarChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// One series of error bars: a bar from `m - s` to `m + s` and a dot at `m` for each
/// `(x, m, s)`, with a legend entry `label`.
fn error_bars(chart: &mut BarChart<'_, '_>, pts: &[(f64, f64, f64)], c: RGBColor, label: &str) -> Result<()> {
    chart.draw_series(pts.iter().map(|&(x, m, s)| PathElement::new(vec![(x, m - s), (x, m + s)], c.stroke_width(2)))).map_err(fig_err)?;
    chart
        .draw_series(pts.iter().map(|&(x, m, _)| Circle::new((x, m), 5, c.filled())))
        .map_err(fig_err)?
        .label(label)
        .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
    Ok(())
}

/// Error-bar chart of the profit rates (mean ± standard deviation) per material count.
pub fn profit_rate_chart(rows: &[Row], path: &Path) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let ymax =
            rows.iter().map(|r| (r.mpc_mean + r.mpc_sd).max(r.twin_mean + r.twin_sd).max(r.best_mean + r.best_sd)).fold(1.0f64, f64::max)
                * 1.1;
        let ymin =
            rows.iter().map(|r| (r.mpc_mean - r.mpc_sd).min(r.twin_mean - r.twin_sd).min(r.best_mean - r.best_sd)).fold(0.0f64, f64::min);
        let xs: Vec<f64> = rows.iter().map(|r| r.materials as f64).collect();
        let (x0, x1) = (xs.iter().cloned().fold(f64::INFINITY, f64::min) - 0.6, xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + 0.6);
        let mut chart = ChartBuilder::on(&root)
            .caption("Profit rate, mean ± standard deviation", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, ymin..ymax)
            .map_err(fig_err)?;
        chart.configure_mesh().x_desc("materials").y_desc("profit rate ($/h)").x_labels(rows.len().max(2)).draw().map_err(fig_err)?;
        let groups: [Group; 4] = [
            ("MPC", |r| (r.mpc_mean, r.mpc_sd), -0.24),
            ("constant twin", |r| (r.twin_mean, r.twin_sd), -0.08),
            ("best constant", |r| (r.best_mean, r.best_sd), 0.08),
            ("oracle MPC (bound)", |r| (r.oracle_mean.unwrap_or(f64::NAN), r.oracle_sd.unwrap_or(0.0)), 0.24),
        ];
        for (k, (label, get, off)) in groups.iter().enumerate() {
            if rows.iter().any(|r| !get(r).0.is_finite()) {
                continue;
            }
            let c = COLOURS[k];
            let pts: Vec<(f64, f64, f64)> = rows
                .iter()
                .map(|r| {
                    let (m, s) = get(r);
                    (r.materials as f64 + off, m, s)
                })
                .collect();
            error_bars(&mut chart, &pts, c, label)?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(fig_err)?;
        root.present().map_err(fig_err)?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}

/// Error-bar chart of categories (x at 1, 2, ... labelled by `cases[k].0`), each with the
/// series `labels` as (mean, standard deviation), written to `path`.
pub(super) fn category_error_bars(
    path: &Path,
    title: &str,
    y_desc: &str,
    labels: &[&str],
    cases: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(fig_err)?;
        let all = cases.iter().flat_map(|(_, v)| v.iter());
        let ymax = all.clone().map(|(m, s)| m + s).fold(1.0f64, f64::max) * 1.1;
        let ymin = all.map(|(m, s)| m - s).fold(0.0f64, f64::min);
        let k = cases.len() as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.4..k + 0.6, ymin..ymax)
            .map_err(fig_err)?;
        let name = |x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 1.0 && i <= k {
                cases[i as usize - 1].0.clone()
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .y_desc(y_desc)
            .x_labels(4 * cases.len() + 1)
            .x_label_formatter(&name)
            .disable_x_mesh()
            .draw()
            .map_err(fig_err)?;
        let width = 0.5 / labels.len().max(1) as f64;
        for (j, label) in labels.iter().enumerate() {
            let c = COLOURS[j % COLOURS.len()];
            let off = (j as f64 - (labels.len() as f64 - 1.0) / 2.0) * width;
            let pts: Vec<(f64, f64, f64)> = cases.iter().enumerate().map(|(i, (_, v))| (i as f64 + 1.0 + off, v[j].0, v[j].1)).collect();
            error_bars(&mut chart, &pts, c, label)?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(fig_err)?;
        root.present().map_err(fig_err)?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}
