//! Curves against their index (epoch or iteration, from 1): one series per method or
//! run, ticks and grid on both axes, a legend when the series are named, and a
//! logarithmic y axis for losses.

use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;

use super::{FONT, PALETTE, empty_svg, legend, mesh, plot_err, swatch};
use crate::{Error, Result};

/// Pixel size of every curve plot.
const SIZE: (u32, u32) = (720, 420);

/// How the y axis is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YScale {
    /// Linear, spanning every value and 0.
    Linear,
    /// Logarithmic, spanning every value (all must be positive).
    Log,
    /// Logarithmic when every finite value is positive, linear otherwise (a loss that can
    /// go negative, such as a Gaussian negative log-likelihood, stays readable).
    LogIfPositive,
}

/// The finite runs of `ys` as (index from 1, value) segments: a NaN or infinity breaks the
/// line instead of bending it to the plot's edge.
fn segments(ys: &[f32]) -> Vec<Vec<(u32, f64)>> {
    let mut out: Vec<Vec<(u32, f64)>> = Vec::new();
    let mut current = Vec::new();
    for (i, &y) in ys.iter().enumerate() {
        if y.is_finite() {
            current.push((i as u32 + 1, f64::from(y)));
        } else if !current.is_empty() {
            out.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// Pixels of the legend box for `n` entries (plus its margin): room kept above the curves.
fn legend_px(n: usize) -> f64 {
    if n == 0 { 0.0 } else { 22.0 + 19.0 * n as f64 }
}

/// Height of the plotting area, pixels (the figure less caption, margins and x labels).
const PLOT_PX: f64 = 320.0;

/// The y range to draw: (low, high), padded so no curve lies on the frame and the
/// legend (`legend` pixels at the top) does not cover a curve.
fn y_range(lo: f64, hi: f64, log: bool, legend: f64) -> (f64, f64) {
    let room = legend / (PLOT_PX - legend).max(PLOT_PX / 4.0);
    if log {
        let (lo, hi) = if hi / lo < 1.5 {
            (lo / 1.25, hi * 1.25)
        } else {
            (lo, hi)
        };
        let (l0, l1) = (lo.log10() - 0.04, hi.log10() + 0.04);
        (10f64.powf(l0), 10f64.powf(l1 + (l1 - l0) * room))
    } else {
        let (lo, hi) = (lo.min(0.0), hi.max(0.0));
        let span = (hi - lo).max(1e-6);
        (
            if lo < 0.0 { lo - 0.05 * span } else { lo },
            hi + 0.05 * span + span * room,
        )
    }
}

/// Ticks of a logarithmic axis over [lo, hi]: 1-2-5 of every decade; only the decades
/// when that gives more than ten; every digit, or evenly spaced round numbers, when the
/// range is too narrow for three.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let pick = |mantissas: &[f64]| -> Vec<f64> {
        (e0..=e1)
            .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
            .filter(|v| (lo..=hi).contains(v))
            .collect()
    };
    let fine = pick(&[1.0, 2.0, 5.0]);
    if fine.len() > 10 {
        return pick(&[1.0]);
    }
    if fine.len() >= 3 {
        return fine;
    }
    let digits = pick(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
    if (3..=10).contains(&digits.len()) {
        return digits;
    }
    // A narrow range: round steps of 1, 2 or 5 × 10^n, about five of them.
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// A tick label with at most three significant digits and no trailing zeros.
fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0".to_string();
    }
    let digits = (2 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// An SVG plot of several named series against their index (from 1). Non-finite values
/// break a series' line; a series with no finite value keeps its legend entry, marked
/// "(no finite values)". Fails with [`Error::Plot`] when there is nothing to draw, or
/// when [`YScale::Log`] meets a value ≤ 0.
pub fn curves_svg(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(&str, &[f32])],
    scale: YScale,
) -> Result<String> {
    let finite = || {
        series
            .iter()
            .flat_map(|(_, ys)| ys.iter().copied())
            .filter(|v| v.is_finite())
            .map(f64::from)
    };
    let (Some(lo), Some(hi)) = (finite().reduce(f64::min), finite().reduce(f64::max)) else {
        return Err(Error::Plot(format!("{title}: no finite value to draw")));
    };
    let log = match scale {
        YScale::Linear => false,
        YScale::Log if lo <= 0.0 => {
            return Err(Error::Plot(format!(
                "{title}: a logarithmic axis cannot show {lo}"
            )));
        }
        YScale::Log => true,
        YScale::LogIfPositive => lo > 0.0,
    };
    let len = series
        .iter()
        .map(|(_, ys)| ys.len())
        .max()
        .unwrap_or(0)
        .max(2) as u32;
    let named = series.iter().filter(|(n, _)| !n.is_empty()).count();
    let (y0, y1) = y_range(lo, hi, log, legend_px(named));
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut builder = ChartBuilder::on(&root);
        builder
            .caption(title, (FONT, 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64);
        if log {
            let chart = builder
                .build_cartesian_2d(
                    1u32..len,
                    (y0..y1).log_scale().with_key_points(log_ticks(y0, y1)),
                )
                .map_err(plot_err)?;
            draw(chart, xlabel, ylabel, series)?;
        } else {
            let chart = builder
                .build_cartesian_2d(1u32..len, y0..y1)
                .map_err(plot_err)?;
            draw(chart, xlabel, ylabel, series)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(s)
}

/// Mesh, series and legend on a built chart (linear or logarithmic y).
fn draw<'a, Y>(
    mut chart: ChartContext<
        'a,
        SVGBackend<'a>,
        Cartesian2d<plotters::coord::types::RangedCoordu32, Y>,
    >,
    xlabel: &str,
    ylabel: &str,
    series: &[(&str, &[f32])],
) -> Result<()>
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    mesh(&mut chart, (xlabel, ylabel), 13)
        .x_labels(10)
        .y_labels(8)
        .y_label_formatter(&|v| tick_label(*v))
        .draw()
        .map_err(plot_err)?;
    let named = series.iter().any(|(n, _)| !n.is_empty());
    for (k, (name, ys)) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let style = colour.stroke_width(2);
        let parts = segments(ys);
        for (j, part) in parts.iter().enumerate() {
            let drawn = if part.len() == 1 {
                chart
                    .draw_series(part.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(plot_err)?
            } else {
                chart
                    .draw_series(LineSeries::new(part.iter().copied(), style))
                    .map_err(plot_err)?
            };
            if j == 0 && !name.is_empty() {
                drawn.label(*name).legend(swatch(colour));
            }
        }
        if parts.is_empty() && !name.is_empty() {
            chart
                .draw_series(std::iter::empty::<Circle<(u32, f64), i32>>())
                .map_err(plot_err)?
                .label(format!("{name} (no finite values)"))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 4), (x + 18, y + 4)], colour.stroke_width(1))
                });
        }
    }
    if named {
        legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
    }
    Ok(())
}

/// An SVG plot of `ys` against their index (epochs from 1), on a logarithmic y axis when
/// every value is positive (a loss curve); a clearly marked empty plot when nothing is
/// finite.
pub fn line_svg(title: &str, ylabel: &str, ys: &[f32]) -> String {
    curves_svg(title, "epoch", ylabel, &[("", ys)], YScale::LogIfPositive)
        .unwrap_or_else(|e| empty_svg(title, &no_data_reason(&e), SIZE))
}

/// An SVG plot of several series against their index (from 1), with a legend when the
/// series are named. The y range is linear and spans every series and 0; a clearly
/// marked empty plot when nothing is finite.
pub fn lines_svg(title: &str, xlabel: &str, ylabel: &str, series: &[(&str, &[f32])]) -> String {
    curves_svg(title, xlabel, ylabel, series, YScale::Linear)
        .unwrap_or_else(|e| empty_svg(title, &no_data_reason(&e), SIZE))
}

fn no_data_reason(e: &Error) -> String {
    match e {
        Error::Plot(m) if m.ends_with("no finite value to draw") => {
            "no finite value to draw".to_string()
        }
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::super::{NO_DATA, series_lines, texts};
    use super::*;

    #[test]
    fn curves_carry_series_legend_and_ticks() {
        let a: Vec<f32> = (0..30).map(|i| i as f32 / 30.0).collect();
        let b: Vec<f32> = (0..20).map(|i| 1.0 - i as f32 / 40.0).collect();
        let svg = lines_svg(
            "t: SR",
            "iteration",
            "SR",
            &[("SDPPO", &a), ("L-SDPPO", &b)],
        );
        assert!(svg.starts_with("<svg"));
        assert_eq!(series_lines(&svg), 2, "one line per series");
        let t = texts(&svg);
        assert!(
            t.contains(&"SDPPO") && t.contains(&"L-SDPPO"),
            "legend: {t:?}"
        );
        assert!(
            t.contains(&"iteration") && t.contains(&"SR"),
            "axis titles: {t:?}"
        );
        assert!(t.contains(&"10") && t.contains(&"20"), "x ticks: {t:?}");
        assert!(
            t.contains(&"0") && t.contains(&"0.6"),
            "y ticks from 0: {t:?}"
        );
        assert!(
            svg.contains("#4682B4") && svg.contains("#FF8C00"),
            "palette"
        );
    }

    #[test]
    fn a_positive_loss_curve_is_drawn_on_a_log_axis() {
        let loss: Vec<f32> = (0..100).map(|i| 1.0 / (1.0 + i as f32)).collect();
        let svg = line_svg("loss", "loss", &loss);
        assert_eq!(series_lines(&svg), 1);
        assert!(!svg.contains(NO_DATA));
        // Decades of a log axis appear as ticks.
        let t = texts(&svg);
        assert!(
            ["0.01", "0.1", "0.5", "1"].iter().all(|v| t.contains(v)),
            "{t:?}"
        );
        // A negative log-likelihood falls back to a linear axis.
        let nll = [0.5f32, -0.2, -1.0];
        assert!(!line_svg("nll", "NLL", &nll).contains(NO_DATA));
        assert!(matches!(
            curves_svg("nll", "epoch", "NLL", &[("", &nll)], YScale::Log),
            Err(Error::Plot(_))
        ));
    }

    #[test]
    fn log_axes_get_at_least_three_ticks() {
        for (lo, hi) in [
            (0.65, 1.5),
            (0.02, 1.0),
            (1e-4, 10.0),
            (0.97, 1.02),
            (3.0, 40.0),
        ] {
            let t = log_ticks(lo, hi);
            assert!(t.len() >= 3 && t.len() <= 11, "{lo}..{hi}: {t:?}");
            assert!(t.iter().all(|v| (lo..=hi).contains(v)), "{t:?}");
        }
        assert_eq!(tick_label(0.05), "0.05");
        assert_eq!(tick_label(1.0), "1");
        assert_eq!(tick_label(0.7000000001), "0.7");
    }

    #[test]
    fn empty_and_nan_series_do_not_panic() {
        let empty = line_svg("nothing", "loss", &[]);
        assert!(
            empty.starts_with("<svg") && empty.contains(NO_DATA),
            "{empty}"
        );
        let nan = lines_svg("nan", "it", "SR", &[("a", &[f32::NAN, f32::NAN])]);
        assert!(nan.contains(NO_DATA));
        assert!(curves_svg("x", "i", "y", &[], YScale::Linear).is_err());
        // A NaN inside a series breaks its line in two; an all-NaN series keeps its
        // legend entry, marked.
        let gap = lines_svg(
            "gap",
            "it",
            "SR",
            &[("a", &[0.1, 0.2, f32::NAN, 0.4, 0.5]), ("b", &[f32::NAN])],
        );
        assert_eq!(series_lines(&gap), 2, "{gap}");
        assert!(gap.contains("b (no finite values)"));
        // One point is a dot, not an invisible line.
        let one = line_svg("one", "loss", &[0.3]);
        assert!(one.contains("<circle") && !one.contains(NO_DATA));
    }
}
