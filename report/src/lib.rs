//! `report`: the results of `lsdppo` runs as tables and figures.
//!
//! What it is for: reading run folders (`<runs>/<task>/<method>/eval.json`, fine-tuning
//! logs, kept blobs and episodes) into typed rows ([`runs`]), the paper's Table II and
//! Table III as Markdown and CSV ([`tables`]), the whole report folder ([`folder`]), and
//! plots as SVG ([`plot`]): loss and learning curves, and trajectory views. What it is not
//! for: command-line parsing, printing or JSON (that is `tools`, the thin command over
//! this crate), or counting energy (that is `infer-core`, priced through `train::energy`).
//! It may depend on `sim` and `train`, never on `expert` or `tools`.
//!
//! Plots are drawn with [`plotters`]: a maintained plotting crate whose SVG backend is
//! pure Rust and needs no system library, and which brings the ticks, grids, legends,
//! logarithmic axes and fixed-ratio ranges hand-written SVG lacked. Only the SVG backend is
//! built: plotters' bitmap backend needs a font rasteriser for its text, and the ones it
//! offers either link the system's fontconfig and freetype or need a font file shipped
//! with the project, so the report writes no PNG (an SVG renders in any browser and in
//! `rsvg-convert`).

mod error;
pub mod folder;
pub mod plot;
pub mod runs;
pub mod stats;
pub mod tables;

pub use error::{Error, Result};
pub use folder::{Report, write_report};
pub use runs::{Entry, collect, read_entry};
pub use tables::{Comparison, Table, comparisons, seeds_table, significance, table2, table3};
