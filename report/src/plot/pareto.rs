//! Success against energy (`lsdppo sweep`): one marker per evaluated point with its 95 %
//! interval as a vertical error bar, the Pareto front joined by a line in order of energy
//! and its points drawn larger, in another colour. Not for deciding which points are on
//! the front (the caller says so) or for writing files.

use plotters::prelude::*;

use super::{FONT, PALETTE, empty_svg, legend, mesh, plot_err, swatch};
use crate::Result;

/// Pixel size of the plot.
const SIZE: (u32, u32) = (760, 460);

/// One point of a success-against-energy plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParetoPoint {
    /// Energy, µJ (x).
    pub energy: f64,
    /// Success rate (y).
    pub success: f64,
    /// 95 % interval of the success rate (the error bar).
    pub ci95: [f64; 2],
    /// On the Pareto front.
    pub pareto: bool,
}

/// The Pareto flags of (success, energy) pairs: a point is on the front when no other
/// has success higher or equal and energy lower or equal with at least one strictly
/// better. A point with a non-finite value is never on the front and dominates nothing.
pub fn pareto_flags(points: &[(f64, f64)]) -> Vec<bool> {
    let ok = |(s, e): (f64, f64)| s.is_finite() && e.is_finite();
    points
        .iter()
        .map(|&(s, e)| {
            ok((s, e))
                && !points
                    .iter()
                    .any(|&(s2, e2)| ok((s2, e2)) && s2 >= s && e2 <= e && (s2 > s || e2 < e))
        })
        .collect()
}

/// The SVG plot of `points` (success in [0, 1] against energy in µJ on a linear axis);
/// a marked empty plot when no point has a finite energy.
pub fn pareto_svg(title: &str, xlabel: &str, points: &[ParetoPoint]) -> String {
    pareto_svg_labelled(title, xlabel, points, &[])
}

/// [`pareto_svg`] with a name written beside each point (`labels[i]` for `points[i]`;
/// points past the end of `labels` have none), for plots whose points are methods.
pub fn pareto_svg_labelled(
    title: &str,
    xlabel: &str,
    points: &[ParetoPoint],
    labels: &[String],
) -> String {
    draw(title, xlabel, points, labels).unwrap_or_else(|e| empty_svg(title, &e.to_string(), SIZE))
}

fn draw(title: &str, xlabel: &str, points: &[ParetoPoint], labels: &[String]) -> Result<String> {
    let keep = |p: &ParetoPoint| p.energy.is_finite() && p.success.is_finite();
    let named: Vec<(ParetoPoint, &str)> = points
        .iter()
        .enumerate()
        .filter(|(_, p)| keep(p))
        .map(|(i, p)| (*p, labels.get(i).map_or("", String::as_str)))
        .collect();
    let pts: Vec<ParetoPoint> = named.iter().map(|(p, _)| *p).collect();
    let (Some(lo), Some(hi)) = (
        pts.iter().map(|p| p.energy).reduce(f64::min),
        pts.iter().map(|p| p.energy).reduce(f64::max),
    ) else {
        return Err(crate::Error::Plot("no point with a finite energy".into()));
    };
    let pad = ((hi - lo) * 0.08).max(hi.abs() * 0.02).max(1e-9);
    let (x0, x1) = (lo - pad, hi + pad);
    let (front_colour, other_colour) = (PALETTE[3], PALETTE[0]);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, 0.0f64..1.2)
            .map_err(plot_err)?;
        mesh(&mut chart, (xlabel, "success rate (95 % interval)"), 13)
            .x_labels(8)
            .y_labels(7)
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(pts.iter().map(|p| {
                let c = if p.pareto { front_colour } else { other_colour };
                PathElement::new(
                    vec![(p.energy, p.ci95[0]), (p.energy, p.ci95[1])],
                    c.mix(0.6).stroke_width(1),
                )
            }))
            .map_err(plot_err)?;
        let mut front: Vec<(f64, f64)> = pts
            .iter()
            .filter(|p| p.pareto)
            .map(|p| (p.energy, p.success))
            .collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        chart
            .draw_series(LineSeries::new(
                front.iter().copied(),
                front_colour.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label("Pareto front")
            .legend(swatch(front_colour));
        chart
            .draw_series(
                front
                    .iter()
                    .map(|&p| Circle::new(p, 6, front_colour.filled())),
            )
            .map_err(plot_err)?;
        chart
            .draw_series(
                pts.iter()
                    .filter(|p| !p.pareto)
                    .map(|p| Circle::new((p.energy, p.success), 4, other_colour.filled())),
            )
            .map_err(plot_err)?
            .label("dominated")
            .legend(swatch(other_colour));
        // Points at the same place share one label, their names joined in order.
        let mut spots: Vec<((f64, f64), String)> = Vec::new();
        for (p, l) in named.iter().filter(|(_, l)| !l.is_empty()) {
            let at = (p.energy, p.success);
            match spots.iter_mut().find(|(q, _)| *q == at) {
                Some((_, text)) => {
                    text.push_str(", ");
                    text.push_str(l);
                }
                None => spots.push((at, (*l).to_owned())),
            }
        }
        chart
            .draw_series(
                spots
                    .into_iter()
                    .map(|(at, text)| Text::new(text, at, (FONT, 12).into_font().color(&BLACK))),
            )
            .map_err(plot_err)?;
        legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
        root.present().map_err(plot_err)?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_front_is_one_line_and_every_point_has_an_error_bar() {
        let p = |energy, success, pareto| ParetoPoint {
            energy,
            success,
            ci95: [success - 0.1, success + 0.1],
            pareto,
        };
        let svg = pareto_svg(
            "t",
            "µJ per chunk",
            &[p(1.0, 0.5, true), p(2.0, 0.9, true), p(2.5, 0.6, false)],
        );
        assert_eq!(
            super::super::series_lines(&svg),
            1 + 3,
            "front + 3 error bars"
        );
        assert!(super::super::texts(&svg).contains(&"Pareto front"));
        let empty = pareto_svg("t", "x", &[]);
        assert!(empty.contains(super::super::NO_DATA));
        let named = pareto_svg_labelled(
            "t",
            "x",
            &[
                p(1.0, 0.5, true),
                p(f64::NAN, 0.9, false),
                p(2.5, 0.6, true),
            ],
            &["SDP".into(), "skipped".into(), "L-SDPPO".into()],
        );
        let texts = super::super::texts(&named);
        assert!(
            texts.contains(&"SDP") && texts.contains(&"L-SDPPO"),
            "{texts:?}"
        );
        assert!(
            !texts.contains(&"skipped"),
            "a point without energy is not drawn"
        );
        let shared = pareto_svg_labelled(
            "t",
            "x",
            &[p(1.0, 0.5, true), p(1.0, 0.5, true)],
            &["GBC".into(), "PPO".into()],
        );
        assert!(super::super::texts(&shared).contains(&"GBC, PPO"));
    }
}
