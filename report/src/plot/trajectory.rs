//! The three orthogonal views (top x–y, side x–z, front y–z) of an episode's end-effector
//! and object paths in the cabin frame, metres, each view with the same scale on both of
//! its axes so a circle stays a circle.

use plotters::prelude::*;
use sim::Episode;

use super::{FONT, PALETTE, empty_svg, legend, mesh, plot_err, swatch};
use crate::Result;

/// Pixel size of the three-view figure.
const SIZE: (u32, u32) = (1140, 430);

/// The views: title and the two pose coordinates they show.
const VIEWS: [(&str, usize, usize); 3] = [
    ("top view (x, y)", 0, 1),
    ("side view (x, z)", 0, 2),
    ("front view (y, z)", 1, 2),
];

const AXIS: [&str; 3] = ["x (m)", "y (m)", "z (m)"];

/// Margin and label areas of one view, pixels.
const MARGIN: u32 = 10;
const X_LABELS: u32 = 36;
const Y_LABELS: u32 = 58;

/// The SVG text of the three views; a clearly marked empty figure when the episode has no
/// finite pose.
pub fn episode_svg(ep: &Episode) -> String {
    let title = format!(
        "{} — seed {}, {} steps, success: {}",
        ep.task,
        ep.seed,
        ep.len(),
        ep.succeeded()
    );
    let finite = |poses: &[[f32; 7]]| poses.iter().all(|p| p[..3].iter().all(|v| v.is_finite()));
    if ep.ee_poses.is_empty() || !finite(&ep.ee_poses) || !finite(&ep.object_poses) {
        return empty_svg(&title, "the episode has no finite poses", SIZE);
    }
    draw(ep, &title).unwrap_or_else(|e| empty_svg(&title, &e.to_string(), SIZE))
}

/// (low, high) of coordinates `a` and `b` over both paths.
fn bounds(paths: &[&[(f64, f64)]]) -> ((f64, f64), (f64, f64)) {
    let pts = || paths.iter().flat_map(|p| p.iter());
    let fold = |f: fn(&(f64, f64)) -> f64| {
        pts()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    };
    (fold(|p| p.0), fold(|p| p.1))
}

/// A tick label in metres with enough decimals for about six ticks over `span` (at least
/// two), and no negative zero.
fn metres(v: f64, span: f64) -> String {
    let decimals = (-(span / 6.0).log10()).ceil().clamp(2.0, 5.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

fn draw(ep: &Episode, title: &str) -> Result<String> {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let body = root.titled(title, (FONT, 17)).map_err(plot_err)?;
        let panels = body.split_evenly((1, 3));
        let (ee_colour, obj_colour) = (PALETTE[0], PALETTE[1]);
        for (k, ((view, a, b), panel)) in VIEWS.iter().zip(&panels).enumerate() {
            let pts = |poses: &[[f32; 7]]| -> Vec<(f64, f64)> {
                poses
                    .iter()
                    .map(|p| (f64::from(p[*a]), f64::from(p[*b])))
                    .collect()
            };
            let (ee, obj) = (pts(&ep.ee_poses), pts(&ep.object_poses));
            let ((lo_u, hi_u), (lo_v, hi_v)) = bounds(&[&ee, &obj]);
            // One scale on both axes: the larger span (10 % padding, at least 2 cm) sets
            // metres per pixel, and the other axis gets the span its pixels cover.
            let area = panel.titled(view, (FONT, 14)).map_err(plot_err)?;
            let (w, h) = area.dim_in_pixel();
            let pw = f64::from(w.saturating_sub(Y_LABELS + 2 * MARGIN).max(1));
            let ph = f64::from(h.saturating_sub(X_LABELS + 2 * MARGIN).max(1));
            let span = (hi_u - lo_u).max(hi_v - lo_v).max(0.02) * 1.1;
            let per_px = span / pw.min(ph);
            let (su, sv) = (per_px * pw, per_px * ph);
            let (cu, cv) = ((lo_u + hi_u) / 2.0, (lo_v + hi_v) / 2.0);
            let mut chart = ChartBuilder::on(&area)
                .margin(MARGIN)
                .x_label_area_size(X_LABELS)
                .y_label_area_size(Y_LABELS)
                .build_cartesian_2d(cu - su / 2.0..cu + su / 2.0, cv - sv / 2.0..cv + sv / 2.0)
                .map_err(plot_err)?;
            mesh(&mut chart, (AXIS[*a], AXIS[*b]), 12)
                .x_labels(6)
                .y_labels(6)
                .x_label_formatter(&|v| metres(*v, su))
                .y_label_formatter(&|v| metres(*v, sv))
                .draw()
                .map_err(plot_err)?;
            for (path, colour, name) in [
                (&ee, ee_colour, "end effector"),
                (&obj, obj_colour, "object"),
            ] {
                let line = chart
                    .draw_series(LineSeries::new(
                        path.iter().copied(),
                        colour.stroke_width(2),
                    ))
                    .map_err(plot_err)?;
                if k == 0 {
                    line.label(name).legend(swatch(colour));
                }
                let (Some(&first), Some(&last)) = (path.first(), path.last()) else {
                    continue;
                };
                let start = chart
                    .draw_series(std::iter::once(Circle::new(
                        first,
                        5,
                        colour.stroke_width(2),
                    )))
                    .map_err(plot_err)?;
                if k == 0 && name == "object" {
                    start
                        .label("start")
                        .legend(|(x, y)| Circle::new((x + 9, y), 5, BLACK.stroke_width(2)));
                }
                let end = chart
                    .draw_series(std::iter::once(
                        EmptyElement::at(last)
                            + Rectangle::new([(-5, -5), (5, 5)], colour.filled()),
                    ))
                    .map_err(plot_err)?;
                if k == 0 && name == "object" {
                    end.label("end").legend(|(x, y)| {
                        Rectangle::new([(x + 4, y - 5), (x + 14, y + 5)], BLACK.filled())
                    });
                }
            }
            if k == 0 {
                legend(&mut chart, SeriesLabelPosition::UpperLeft, 12)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode() -> Episode {
        sim::bench::random_episode("stow", &sim::Params::default(), 3, 30).expect("episode")
    }

    #[test]
    fn three_views_of_two_paths_with_legend_and_ticks() {
        let svg = episode_svg(&episode());
        assert!(svg.starts_with("<svg"));
        assert_eq!(
            super::super::series_lines(&svg),
            6,
            "two paths in three views"
        );
        let t = super::super::texts(&svg);
        for label in [
            "end effector",
            "object",
            "start",
            "end",
            "x (m)",
            "z (m)",
            "top view (x, y)",
        ] {
            assert!(t.contains(&label), "{label}: {t:?}");
        }
        assert!(t.iter().any(|l| l.contains('.')), "numeric ticks: {t:?}");
        assert!(svg.contains("#4682B4") && svg.contains("#FF8C00"));
    }

    #[test]
    fn tick_labels_have_enough_decimals_and_no_negative_zero() {
        assert_eq!(metres(-0.0001, 0.4), "0.00");
        assert_eq!(metres(0.125, 0.4), "0.12");
        assert_eq!(metres(0.3016, 0.022), "0.302");
    }

    #[test]
    fn an_episode_without_poses_is_a_marked_empty_figure() {
        let mut ep = episode();
        ep.ee_poses.clear();
        assert!(episode_svg(&ep).contains(super::super::NO_DATA));
        let mut ep = episode();
        ep.object_poses[3][0] = f32::NAN;
        assert!(episode_svg(&ep).contains(super::super::NO_DATA));
    }
}
