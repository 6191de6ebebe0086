//! Pictures and pages people read: per-plane deviation images ([`deviation`]), plots
//! ([`plot`]), a software-rendered view of a resected bone ([`render`]) and self-contained
//! HTML pages ([`html`]), each picture an [`Rgb`] canvas with its PNG encoding ([`image`]).
//!
//! This crate depends on no crate of ours: callers hand it plain data (millimetres, degrees,
//! seconds at this edge). It draws with `plotters` on an RGB buffer, writes text with the
//! embedded DejaVu Sans through `ab_glyph` (no system fonts, no fontconfig), and encodes PNG
//! with `png`. The real-time loop never links it: the `tka-controller` binary uses it behind
//! the controller package's default `report` feature, and `tka-sim` for its reports.
//!
//! ```
//! use tka_report::html::references;
//! use tka_report::{Page, Td, plot};
//!
//! # fn main() -> Result<(), tka_report::Error> {
//! // A picture: the histogram of five runs' position errors, as PNG bytes.
//! let errors_mm = [0.04, 0.06, 0.05, 0.11, 0.07];
//! let picture = plot::histogram("Position error", "mm", &errors_mm, 5, &[])?;
//! assert_eq!((picture.width, picture.height), plot::SIZE);
//! let png = picture.to_png("Position error", "five runs")?;
//! assert!(png.starts_with(b"\x89PNG"));
//!
//! // A page showing it, with a table.
//! let mut page = Page::new("Accuracy");
//! page.table(
//!     &["run", "position error (mm)"],
//!     &[vec![Td::Text("1".into()), Td::num(Some(0.04), 3)]],
//! )
//! .figure("errors.png", "position error of every run", None);
//! let html = page.finish();
//! assert!(html.contains("<td class=\"num\">0.040</td>"));
//! assert!(references(&html).iter().all(|r| r == "errors.png"));
//! # Ok(())
//! # }
//! ```

// The pictures.
pub mod deviation;
pub mod image;
pub mod plot;
pub mod render;

// The pages.
pub mod html;

mod error;
mod font;

pub use deviation::{Cell, DeviationMap};
pub use error::Error;
pub use html::{Page, Td};
pub use image::Rgb;
pub use render::{Mesh, View, render_views};
