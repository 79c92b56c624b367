//! The figures `nrvlm plot` draws: a training curve, and horizontal bars with intervals
//! (success and IF per eval report, BLEU and ROUGE-L per instruction source).

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::figure::{padded, DrawResult, Figure, FAMILY, PALETTE};

/// One line of a training curve; `dashed` for the validation series.
pub struct Line {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

pub struct Curve {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub lines: Vec<Line>,
}

impl Figure for Curve {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let all = || self.lines.iter().flat_map(|l| l.points.iter());
        let x0 = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let x1 = all().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let y_lo = all().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let y_hi = all().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let span = (y_hi - y_lo).abs().max(1e-9);
        let (y0, y1) = (y_lo - 0.05 * span, y_hi + 0.05 * span);
        let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FAMILY, 22))
            .margin(16)
            .margin_right(40)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_label_formatter(&|x| format!("{x:.0}"))
            .x_desc(&self.x_desc)
            .y_desc(&self.y_desc)
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 16))
            .draw()?;
        for (i, line) in self.lines.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            if line.dashed {
                chart
                    .draw_series(DashedLineSeries::new(
                        line.points.clone(),
                        8,
                        5,
                        c.stroke_width(2),
                    ))?
                    .label(&line.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2)));
                chart.draw_series(line.points.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
            } else {
                chart
                    .draw_series(LineSeries::new(line.points.clone(), c.stroke_width(2)))?
                    .label(&line.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            }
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
}

/// A value with its 95% interval.
#[derive(Clone, Copy, Debug)]
pub struct Interval {
    pub value: f64,
    pub low: f64,
    pub high: f64,
}

/// One bar per category, e.g. "success" across eval reports.
pub struct BarSeries {
    pub name: String,
    pub values: Vec<Option<Interval>>,
}

/// Horizontal bars, one group per category (read top to bottom), one bar per series.
pub struct Bars {
    pub title: String,
    pub x_desc: String,
    pub categories: Vec<String>,
    pub series: Vec<BarSeries>,
    /// The axis end (100 for rates in %), else from the data.
    pub x_max: Option<f64>,
}

impl Bars {
    /// A size that gives every bar ~22 px and the longest category name its room.
    pub fn size(&self) -> (u32, u32) {
        let bars = (self.categories.len() * self.series.len().max(1)) as u32;
        (
            self.label_width() + 700,
            150 + 22 * bars + 10 * self.categories.len() as u32,
        )
    }

    fn label_width(&self) -> u32 {
        let longest = self
            .categories
            .iter()
            .map(|c| c.chars().count())
            .max()
            .unwrap_or(0) as u32;
        (24 + 8 * longest).clamp(80, 520)
    }
}

impl Figure for Bars {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let n = self.categories.len().max(1) as f64;
        let m = self.series.len().max(1) as f64;
        let top = self
            .series
            .iter()
            .flat_map(|s| s.values.iter().flatten())
            .map(|v| v.high.max(v.value))
            .fold(0.0, f64::max);
        // Room right of the longest bar for its value.
        let x_max = self.x_max.unwrap_or(top).max(top) * 1.1;
        let x_max = if x_max > 0.0 { x_max } else { padded(0.0, 1.0).1 };
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FAMILY, 22))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(self.label_width())
            .build_cartesian_2d(0f64..x_max, 0f64..n)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(0)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .x_desc(&self.x_desc)
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 16))
            .draw()?;
        // Category i (from the top) spans y in [n-1-i, n-i); its bars share 80% of it.
        let band = 0.8 / m;
        for (j, s) in self.series.iter().enumerate() {
            let c = PALETTE[j % PALETTE.len()];
            // The legend: one swatch per series, bottom left, under the category names.
            let (_, h) = root.dim_in_pixel();
            let y = h as i32 - 44 + 18 * j as i32;
            root.draw(&Rectangle::new([(12, y), (26, y + 12)], c.mix(0.85).filled()))?;
            root.draw(&Text::new(
                s.name.clone(),
                (32, y - 2),
                (FAMILY, 14).into_font().color(&BLACK),
            ))?;
            for (i, v) in s.values.iter().enumerate() {
                let Some(v) = v else { continue };
                let y_top = n - i as f64 - 0.1 - j as f64 * band;
                let y_bottom = y_top - band * 0.9;
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y_bottom), (v.value, y_top)],
                    c.mix(0.85).filled(),
                )))?;
                let mid = (y_top + y_bottom) / 2.0;
                chart.draw_series(std::iter::once(ErrorBar::new_horizontal(
                    mid,
                    v.low,
                    v.value,
                    v.high,
                    BLACK.stroke_width(1),
                    6,
                )))?;
                chart.draw_series(std::iter::once(
                    EmptyElement::at((v.high.max(v.value), mid))
                        + Text::new(
                            format!("{:.1}", v.value),
                            (6, -7),
                            (FAMILY, 13).into_font().color(&BLACK),
                        ),
                ))?;
            }
        }
        // Category names left of the axis, centred on their group.
        for (i, name) in self.categories.iter().enumerate() {
            let (_, py) = chart.backend_coord(&(0.0, n - i as f64 - 0.5));
            root.draw(&Text::new(
                name.clone(),
                (12, py - 8),
                (FAMILY, 14).into_font().color(&BLACK),
            ))?;
        }
        root.present()?;
        Ok(())
    }
}
