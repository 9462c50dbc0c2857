//! Plots as SVG text, drawn with `plotters`: learning and loss curves against the
//! iteration or epoch ([`curves_svg`], [`line_svg`], [`lines_svg`]) and the three
//! orthogonal views of an episode's paths ([`episode_svg`]), and success against energy
//! with the Pareto front marked ([`pareto_svg`]).
//!
//! What it is for: figures with ticks, a grid, a legend, a logarithmic y axis for loss
//! curves and the same scale on both axes of a trajectory view. What it is not for:
//! choosing what to plot (the commands and [`crate::folder`] do) or writing files.
//!
//! A plot with nothing to draw (no series, or no finite value) is not an error for the
//! `String` functions: they return a plot that says "no data" in the middle of its frame,
//! so a run with an empty log still gets a figure a reader understands. [`curves_svg`]
//! returns that case as [`Error::Plot`] for callers that want to know.

mod curves;
mod pareto;
mod trajectory;

pub use curves::{YScale, curves_svg, line_svg, lines_svg};
pub use pareto::{ParetoPoint, pareto_flags, pareto_svg, pareto_svg_labelled};
pub use trajectory::episode_svg;

use plotters::prelude::*;

use crate::Error;

/// Colours of the series, in order (steelblue, darkorange, seagreen, crimson, purple,
/// saddlebrown, deeppink, gray).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(70, 130, 180),
    RGBColor(255, 140, 0),
    RGBColor(46, 139, 87),
    RGBColor(220, 20, 60),
    RGBColor(128, 0, 128),
    RGBColor(139, 69, 19),
    RGBColor(255, 20, 147),
    RGBColor(128, 128, 128),
];

/// The marker an empty plot carries (tests and readers look for it).
pub const NO_DATA: &str = "no data";

/// The data lines of an SVG drawn here: polylines stroked in a [`PALETTE`] colour (axes
/// and grid lines are grey or black). For tests that count the series of a figure.
pub fn series_lines(svg: &str) -> usize {
    let colours: Vec<String> = PALETTE
        .iter()
        .map(|c| format!("stroke=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2))
        .collect();
    svg.lines()
        .filter(|l| l.starts_with("<polyline") && colours.iter().any(|c| l.contains(c.as_str())))
        .count()
}

/// The texts of an SVG drawn here (titles, tick labels, axis titles, legend entries), in
/// drawing order. For tests that look for a label.
pub fn texts(svg: &str) -> Vec<&str> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim())
        })
        .collect()
}

/// Colours of the minor and major grid lines.
const GRID: (RGBColor, RGBColor) = (RGBColor(236, 236, 236), RGBColor(208, 208, 208));

/// The mesh of every plot: axis titles, grid colours and label fonts (`size` px for tick
/// labels, one more for the axis titles); callers add tick counts and formats, then draw.
fn mesh<'a, 'b, DB, X, Y, XT, YT>(
    chart: &'b mut ChartContext<'a, DB, plotters::coord::cartesian::Cartesian2d<X, Y>>,
    (xdesc, ydesc): (&str, &str),
    size: u32,
) -> plotters::chart::MeshStyle<'a, 'b, X, Y, DB>
where
    DB: DrawingBackend,
    X: plotters::coord::ranged1d::Ranged<ValueType = XT>
        + plotters::coord::ranged1d::ValueFormatter<XT>,
    Y: plotters::coord::ranged1d::Ranged<ValueType = YT>
        + plotters::coord::ranged1d::ValueFormatter<YT>,
{
    let mut m = chart.configure_mesh();
    m.x_desc(xdesc)
        .y_desc(ydesc)
        .label_style((FONT, size))
        .axis_desc_style((FONT, size + 1))
        .light_line_style(GRID.0)
        .bold_line_style(GRID.1);
    m
}

/// A legend swatch: a filled bar of the series colour.
fn swatch(colour: RGBColor) -> impl Fn((i32, i32)) -> Rectangle<(i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 4), (x + 18, y + 4)], colour.filled())
}

/// Draws the legend of `chart`'s labelled series at `position`, text of `size` px.
fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    size: u32,
) -> Result<(), Error>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font((FONT, size))
        .draw()
        .map_err(plot_err)
}

/// Font family of every text.
const FONT: &str = "sans-serif";

fn plot_err(e: impl std::fmt::Display) -> Error {
    Error::Plot(e.to_string())
}

/// A plot of `width` × `height` with a title, a frame and `NO_DATA: reason` in the middle.
fn empty_svg(title: &str, reason: &str, (width, height): (u32, u32)) -> String {
    let mut s = String::new();
    let drawn = (|| -> Result<(), Error> {
        let root = SVGBackend::with_string(&mut s, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let area = root.titled(title, (FONT, 18)).map_err(plot_err)?;
        let (w, h) = area.dim_in_pixel();
        let (w, h) = (w as i32, h as i32);
        area.draw(&Rectangle::new(
            [(20, 10), (w - 20, h - 20)],
            BLACK.stroke_width(1),
        ))
        .map_err(plot_err)?;
        let style = TextStyle::from((FONT, 16).into_font()).color(&BLACK).pos(
            plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Center,
            ),
        );
        area.draw(&Text::new(
            format!("{NO_DATA}: {reason}"),
            (w / 2, h / 2),
            style,
        ))
        .map_err(plot_err)?;
        root.present().map_err(plot_err)
    })();
    if drawn.is_err() || s.is_empty() {
        // The backend cannot fail on a String; this keeps the promise of never panicking.
        s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\"><text x=\"20\" y=\"40\">{NO_DATA}: {reason}</text></svg>\n"
        );
    }
    s
}
