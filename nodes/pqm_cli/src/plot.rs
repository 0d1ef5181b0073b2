//! PNG plots: learning curves (success rate and time to goal against
//! epochs, with ±1 std bands over seeds) and metric accuracy.

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use pqm_core::curve::EpochRecord;
use pqm_core::eval::DistanceRow;
use std::path::Path;
use std::sync::Once;

/// One line with an optional ±std band: points `(x, mean, std)`.
pub struct Band {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

/// Makes the bundled DejaVu Sans the `sans-serif` of every chart and caption.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            let _ = plotters::style::register_font("sans-serif", style, dejavu::sans::regular());
        }
    });
}

struct Panel<'a> {
    caption: String,
    x_label: &'a str,
    y_label: &'a str,
    y_range: (f64, f64),
    bands: Vec<Band>,
    diagonal: bool,
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    let x_max = panel
        .bands
        .iter()
        .flat_map(|b| b.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let x_min = panel
        .bands
        .iter()
        .flat_map(|b| b.points.iter().map(|p| p.0))
        .fold(x_max, f64::min)
        .min(0.0);
    // The legend goes in a strip under the chart, so it never hides a curve.
    let mut entries: Vec<(String, ShapeStyle)> = Vec::new();
    if panel.diagonal {
        entries.push(("true distance".into(), BLACK.mix(0.4).stroke_width(1)));
    }
    for (i, band) in panel.bands.iter().enumerate() {
        entries.push((band.label.clone(), COLORS[i % COLORS.len()].stroke_width(2)));
    }
    let line_h = 18;
    let legend_h = 6 + line_h * entries.len() as u32;
    let (_, h) = area.dim_in_pixel();
    let (plot_area, legend_area) = area.split_vertically(h.saturating_sub(legend_h));
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(&panel.caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x_min..x_max, panel.y_range.0..panel.y_range.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc(panel.y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    if panel.diagonal {
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (x_max, x_max)],
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(err)?;
    }
    for (i, band) in panel.bands.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        if band.points.iter().any(|p| p.2 > 0.0) {
            let mut poly: Vec<(f64, f64)> =
                band.points.iter().map(|&(x, m, s)| (x, m + s)).collect();
            poly.extend(band.points.iter().rev().map(|&(x, m, s)| (x, m - s)));
            chart
                .draw_series(std::iter::once(Polygon::new(poly, color.mix(0.2).filled())))
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(
                band.points.iter().map(|&(x, m, _)| (x, m)),
                color.stroke_width(2),
            ))
            .map_err(err)?;
    }
    draw_legend(&legend_area, &entries, line_h)
}

/// The legend strip: one line per entry, its style's stroke then its label.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, ShapeStyle)],
    line_h: u32,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    for (i, (label, style)) in entries.iter().enumerate() {
        let y = 2 + (line_h * i as u32) as i32 + line_h as i32 / 2;
        area.draw(&PathElement::new([(62, y), (84, y)], *style))
            .map_err(err)?;
        area.draw(&Text::new(
            label.as_str(),
            (90, y - 7),
            ("sans-serif", 14).into_font(),
        ))
        .map_err(err)?;
    }
    Ok(())
}

fn draw_panels(path: &Path, title: &str, panels: &[Panel]) -> Result<()> {
    register_font();
    let (width, height) = (560 * panels.len() as u32, 500);
    // Drawn into memory and written by the `png` crate the frames use, so
    // plotters needs no image encoder of its own (`image`, about 25 s of a
    // cold build: docs/BENCHMARKS.md, "Cold build").
    let mut rgb = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e:?}"))?;
        let root = root
            .titled(title, ("sans-serif", 22))
            .map_err(|e| anyhow!("plot: {e:?}"))?;
        let areas = root.split_evenly((1, panels.len()));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        root.present().map_err(|e| anyhow!("plot: {e:?}"))?;
    }
    crate::frames::write_png(path, width, height, &rgb)
}

/// Mean and (population) standard deviation; (0, 0) for no values.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// `(epoch, (success mean, std), (time to goal mean, std))`.
pub type MeanPoint = (usize, (f64, f64), (f64, f64));

/// Per-epoch mean and std over seeds of `(success, time to goal)`, over the
/// epochs every seed has; an epoch no seed scored (an online trainer's
/// epoch without test episodes: `NaN`) is left out.
pub fn mean_curves(seeds: &[Vec<EpochRecord>]) -> Vec<MeanPoint> {
    let n = seeds.iter().map(Vec::len).min().unwrap_or(0);
    (0..n)
        .filter_map(|i| {
            let scored = |f: fn(&EpochRecord) -> f64| -> Vec<f64> {
                seeds
                    .iter()
                    .map(|r| f(&r[i]))
                    .filter(|v| v.is_finite())
                    .collect()
            };
            let (s, t) = (
                scored(|r| r.success_rate),
                scored(|r| r.median_time_to_goal),
            );
            (!s.is_empty() && !t.is_empty())
                .then(|| (seeds[0][i].epoch, mean_std(&s), mean_std(&t)))
        })
        .collect()
}

/// Writes the mean curve over seeds as CSV.
pub fn write_mean_csv(path: &Path, seeds: &[Vec<EpochRecord>]) -> Result<()> {
    let mut s =
        String::from("epoch,seeds,success_mean,success_std,time_to_goal_mean,time_to_goal_std\n");
    for (epoch, (sm, ss), (tm, ts)) in mean_curves(seeds) {
        s.push_str(&format!(
            "{epoch},{},{sm:.4},{ss:.4},{tm:.3},{ts:.3}\n",
            seeds.len()
        ));
    }
    std::fs::write(path, s)?;
    Ok(())
}

fn curve_panels(series: &[(String, Vec<Vec<EpochRecord>>)], t_max: f64) -> Vec<Panel<'static>> {
    let mut success = Vec::new();
    let mut time = Vec::new();
    for (label, seeds) in series {
        let m = mean_curves(seeds);
        success.push(Band {
            label: label.clone(),
            points: m.iter().map(|&(e, (s, sd), _)| (e as f64, s, sd)).collect(),
        });
        time.push(Band {
            label: label.clone(),
            points: m.iter().map(|&(e, _, (t, sd))| (e as f64, t, sd)).collect(),
        });
    }
    vec![
        Panel {
            caption: "success rate".into(),
            x_label: "epoch",
            y_label: "success rate (greedy test episodes)",
            y_range: (0.0, 1.05),
            bands: success,
            diagonal: false,
        },
        Panel {
            caption: "median time to goal".into(),
            x_label: "epoch",
            y_label: "steps",
            y_range: (0.0, t_max),
            bands: time,
            diagonal: false,
        },
    ]
}

fn time_axis_max(series: &[(String, Vec<Vec<EpochRecord>>)]) -> f64 {
    series
        .iter()
        .flat_map(|(_, s)| s.iter().flatten().map(|r| r.median_time_to_goal))
        .fold(1.0, f64::max)
        * 1.1
}

/// Success rate and time to goal of one run.
pub fn single_curve(path: &Path, title: &str, records: &[EpochRecord]) -> Result<()> {
    band_curves(path, title, &[(title.to_string(), vec![records.to_vec()])])
}

/// Mean ±1 std bands over seeds for several series (figure 3).
pub fn band_curves(
    path: &Path,
    title: &str,
    series: &[(String, Vec<Vec<EpochRecord>>)],
) -> Result<()> {
    draw_panels(path, title, &curve_panels(series, time_axis_max(series)))
}

/// Success rate against wall time, one line per series of
/// `(seconds, success rate)` points (figure 6 against the clock).
pub fn wall_curves(path: &Path, title: &str, series: &[(String, Vec<(f64, f64)>)]) -> Result<()> {
    let panel = Panel {
        caption: "success rate".into(),
        x_label: "wall time (s)",
        y_label: "success rate (greedy test episodes)",
        y_range: (0.0, 1.05),
        bands: series
            .iter()
            .map(|(label, points)| Band {
                label: label.clone(),
                points: points.iter().map(|&(t, s)| (t, s, 0.0)).collect(),
            })
            .collect(),
        diagonal: false,
    };
    draw_panels(path, title, &[panel])
}

/// Axis labels of an accuracy plot: bit-flip's (figure 4) or Fetch's (figure 7).
pub const HAMMING_AXES: (&str, &str) = ("true distance (Hamming)", "min_a f(s, s', a)");
pub const STEPS_AXES: (&str, &str) = ("steps taken", "f(s, s', a(s, s')) at the start");

/// Estimate against true distance with ±1 std, and the diagonal (figures 4, 7).
pub fn accuracy(
    path: &Path,
    title: &str,
    (x_label, y_label): (&'static str, &'static str),
    panels: &[(String, Vec<DistanceRow>)],
) -> Result<()> {
    let y_max = panels
        .iter()
        .flat_map(|(_, rows)| {
            rows.iter()
                .map(|r| (r.mean + r.std).max(r.true_distance as f64))
        })
        .fold(1.0, f64::max)
        * 1.05;
    let panels: Vec<Panel> = panels
        .iter()
        .map(|(caption, rows)| Panel {
            caption: caption.clone(),
            x_label,
            y_label,
            y_range: (0.0, y_max),
            bands: vec![Band {
                label: "PQM estimate ±1 std".into(),
                points: rows
                    .iter()
                    .map(|r| (r.true_distance as f64, r.mean, r.std))
                    .collect(),
            }],
            diagonal: true,
        })
        .collect();
    draw_panels(path, title, &panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(epoch: usize, success_rate: f64, median_time_to_goal: f64) -> EpochRecord {
        EpochRecord {
            epoch,
            env_steps: 0,
            opt_steps: 0,
            success_rate,
            median_time_to_goal,
            value_loss: 0.0,
            aimer_loss: 0.0,
            actor_loss: 0.0,
            wall_s: 0.0,
        }
    }

    /// An epoch a seed did not score (`NaN`: an online trainer's epoch
    /// without test episodes) is averaged over the seeds that did, and
    /// left out when none did.
    #[test]
    fn unscored_epochs_are_left_out_of_the_mean() {
        let seeds = vec![
            vec![
                record(1, f64::NAN, f64::NAN),
                record(2, 0.5, 10.0),
                record(3, 1.0, 4.0),
            ],
            vec![
                record(1, f64::NAN, f64::NAN),
                record(2, f64::NAN, f64::NAN),
                record(3, 0.0, 8.0),
            ],
        ];
        let m = mean_curves(&seeds);
        assert_eq!(
            m,
            [(2, (0.5, 0.0), (10.0, 0.0)), (3, (0.5, 0.5), (6.0, 2.0))]
        );
    }
}
