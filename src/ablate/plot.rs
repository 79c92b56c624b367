//! The ablation's figures, each as PNG and SVG (`crate::figure`):
//! - `success-vs-bleu`: one point per source, BLEU with its bootstrap interval against
//!   success with its Wilson interval, and the least-squares line;
//! - `dose-response`: success (solid, with intervals) and IF (dashed) against the
//!   degradation level, one colour per degradation;
//! - `task-heatmap`: success per task (rows) and source (columns).

use std::path::Path;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::report::AblationReport;
use crate::figure::{padded, write_png_svg, DrawResult, FAMILY, PALETTE};

#[derive(Clone, Copy)]
enum Kind {
    SuccessVsBleu,
    DoseResponse,
    Heatmap,
}

struct Figure<'a>(Kind, &'a AblationReport);

impl crate::figure::Figure for Figure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        match self.0 {
            Kind::SuccessVsBleu => success_vs_bleu(root, self.1),
            Kind::DoseResponse => dose_response(root, self.1),
            Kind::Heatmap => heatmap(root, self.1),
        }
    }
}

/// Writes every figure of the report into `dir`.
pub fn figures(report: &AblationReport, dir: &Path) -> Result<()> {
    write_png_svg(
        dir,
        "success-vs-bleu",
        (960, 640),
        &Figure(Kind::SuccessVsBleu, report),
    )?;
    if !report.dose_response.is_empty() {
        write_png_svg(
            dir,
            "dose-response",
            (960, 640),
            &Figure(Kind::DoseResponse, report),
        )?;
    }
    let rows = report.sources.first().map_or(0, |s| s.tasks.len()) as u32;
    let cols = report.sources.len() as u32;
    write_png_svg(
        dir,
        "task-heatmap",
        (310 + 70 * cols, 200 + 30 * rows),
        &Figure(Kind::Heatmap, report),
    )?;
    Ok(())
}

fn success_vs_bleu<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, r: &AblationReport) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let pts: Vec<(f64, f64, f64, f64, f64, f64, &str)> = r
        .sources
        .iter()
        .map(|s| {
            let b = &s.quality[0].bleu;
            (
                b.score,
                b.mean - b.half_width,
                b.mean + b.half_width,
                100.0 * s.success.rate,
                100.0 * s.success.low,
                100.0 * s.success.high,
                s.name.as_str(),
            )
        })
        .collect();
    let (x0, x1) = padded(
        pts.iter().map(|p| p.1.min(p.0)).fold(f64::INFINITY, f64::min),
        pts.iter().map(|p| p.2.max(p.0)).fold(f64::NEG_INFINITY, f64::max),
    );
    let (y0, y1) = padded(
        pts.iter().map(|p| p.4).fold(f64::INFINITY, f64::min),
        pts.iter().map(|p| p.5).fold(f64::NEG_INFINITY, f64::max),
    );
    let fit = r
        .relation
        .across_sources
        .iter()
        .find(|x| x.metric == "BLEU" && x.outcome == "success");
    let caption = match fit {
        Some(f) if f.spearman.coefficient.is_finite() => format!(
            "Success vs BLEU, {} sources (Spearman ρ {:+.2}, p {:.3})",
            pts.len(),
            f.spearman.coefficient,
            f.spearman.p_value
        ),
        _ => format!("Success vs BLEU, {} sources", pts.len()),
    };
    let mut chart = ChartBuilder::on(root)
        .caption(caption, (FAMILY, 22))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1.min(100.0).max(y0 + 1.0))?;
    chart
        .configure_mesh()
        .x_desc(format!(
            "BLEU of the fed instructions (95% bootstrap; {} refs per step)",
            r.references_per_step
        ))
        .y_desc("success % (95% Wilson)")
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 16))
        .draw()?;
    if let Some(f) = fit {
        if f.line.slope.is_finite() {
            let y = |x: f64| f.line.slope * x + f.line.intercept;
            chart
                .draw_series(LineSeries::new(
                    vec![(x0, y(x0)), (x1, y(x1))],
                    RGBColor(150, 150, 150).stroke_width(2),
                ))?
                .label(format!(
                    "least squares: {:+.3} success points per BLEU point",
                    f.line.slope
                ))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(150, 150, 150).stroke_width(2))
                });
        }
    }
    let blue = PALETTE[0];
    chart.draw_series(
        pts.iter()
            .map(|p| ErrorBar::new_vertical(p.0, p.4, p.3, p.5, blue.stroke_width(1), 8)),
    )?;
    chart.draw_series(
        pts.iter()
            .map(|p| ErrorBar::new_horizontal(p.3, p.1, p.0, p.2, blue.stroke_width(1), 8)),
    )?;
    chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.3), 5, blue.filled())))?;
    // Labels alternate above and below in order of BLEU, so neighbours overlap less.
    let mut order: Vec<usize> = (0..pts.len()).collect();
    order.sort_by(|&a, &b| pts[a].0.total_cmp(&pts[b].0));
    chart.draw_series(order.iter().enumerate().map(|(rank, &i)| {
        let p = &pts[i];
        let dy = if rank % 2 == 0 { -20 } else { 6 };
        EmptyElement::at((p.0, p.3))
            + Text::new(p.6.to_string(), (7, dy), (FAMILY, 14).into_font().color(&BLACK))
    }))?;
    if fit.is_some_and(|f| f.line.slope.is_finite()) {
        chart
            .configure_series_labels()
            .label_font((FAMILY, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

fn dose_response<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, r: &AblationReport) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let mut lo: f64 = 100.0;
    let mut hi: f64 = 0.0;
    for s in &r.dose_response {
        for p in &s.points {
            lo = lo
                .min(100.0 * p.success.low)
                .min(100.0 * p.instruction_following.rate);
            hi = hi
                .max(100.0 * p.success.high)
                .max(100.0 * p.instruction_following.rate);
        }
    }
    let (y0, y1) = padded(lo, hi);
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Dose-response: success and IF against the degradation level",
            (FAMILY, 22),
        )
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.03f64..1.03f64, y0..y1.min(100.0).max(y0 + 1.0))?;
    chart
        .configure_mesh()
        .x_desc("degradation level")
        .y_desc("% (success: solid, 95% Wilson; IF: dashed)")
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 16))
        .draw()?;
    for (i, s) in r.dose_response.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        let success: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| (p.level, 100.0 * p.success.rate))
            .collect();
        chart
            .draw_series(LineSeries::new(success.clone(), c.stroke_width(2)))?
            .label(format!("{} success", s.kind))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        chart.draw_series(s.points.iter().map(|p| {
            ErrorBar::new_vertical(
                p.level,
                100.0 * p.success.low,
                100.0 * p.success.rate,
                100.0 * p.success.high,
                c.stroke_width(1),
                8,
            )
        }))?;
        chart.draw_series(success.iter().map(|&(x, y)| Circle::new((x, y), 4, c.filled())))?;
        let follow: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| (p.level, 100.0 * p.instruction_following.rate))
            .collect();
        chart
            .draw_series(DashedLineSeries::new(follow, 8, 5, c.stroke_width(2)))?
            .label(format!("{} IF", s.kind))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}

/// White (0%) to blue (100%).
fn shade(rate: f64) -> RGBColor {
    let t = rate.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(247.0, 8.0), mix(251.0, 69.0), mix(255.0, 148.0))
}

fn heatmap<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, r: &AblationReport) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let Some(first) = r.sources.first() else {
        return Ok(());
    };
    let tasks: Vec<String> = first
        .tasks
        .iter()
        .map(|t| format!("{} ({})", t.task, t.split))
        .collect();
    let names: Vec<String> = r.sources.iter().map(|s| s.name.clone()).collect();
    let (w, h) = root.dim_in_pixel();
    let (left, top, bottom) = (300i32, 60i32, 130i32);
    let cell_w = (w as i32 - left - 10) / names.len().max(1) as i32;
    let cell_h = (h as i32 - top - bottom) / tasks.len().max(1) as i32;
    root.draw(&Text::new(
        "Success % per task and instruction source",
        (left, 18),
        (FAMILY, 20).into_font().color(&BLACK),
    ))?;
    for (ti, task) in tasks.iter().enumerate() {
        let y = top + ti as i32 * cell_h;
        root.draw(&Text::new(
            task.clone(),
            (8, y + cell_h / 2 - 8),
            (FAMILY, 13).into_font().color(&BLACK),
        ))?;
        for (si, s) in r.sources.iter().enumerate() {
            let rate = s.tasks.get(ti).and_then(|t| t.success_rate).unwrap_or(0.0);
            let x = left + si as i32 * cell_w;
            root.draw(&Rectangle::new(
                [(x, y), (x + cell_w - 2, y + cell_h - 2)],
                shade(rate).filled(),
            ))?;
            let ink = if rate > 0.55 { WHITE } else { BLACK };
            root.draw(&Text::new(
                format!("{:.0}", 100.0 * rate),
                (x + cell_w / 2 - 10, y + cell_h / 2 - 8),
                (FAMILY, 13).into_font().color(&ink),
            ))?;
        }
    }
    // Column labels below the grid, turned so long names fit.
    let base = top + tasks.len() as i32 * cell_h + 6;
    for (si, name) in names.iter().enumerate() {
        let x = left + si as i32 * cell_w + cell_w / 2 - 7;
        root.draw(&Text::new(
            name.clone(),
            (x, base),
            (FAMILY, 13)
                .into_font()
                .transform(FontTransform::Rotate90)
                .color(&BLACK),
        ))?;
    }
    root.present()?;
    Ok(())
}
