//! Grouped bars: one group of bars per category (an error source, a method), one bar per
//! series in its colour, against horizontal goal lines, the categories named under the axis.

use plotters::prelude::*;

use super::{Frame, Marker, dashed, fail, frame, legend, marker_rgb, quiet_corner, rgb, span};
use crate::Error;
use crate::font::FAMILY;
use crate::image::Rgb;

/// The data of a bar chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Bars {
    /// The categories along x, in order.
    pub categories: Vec<String>,
    /// Per series: its legend label and one value per category (`NAN`: no bar).
    pub series: Vec<(String, Vec<f64>)>,
}

/// A grouped bar chart of `data` against the horizontal lines `markers`, y from 0 (or the
/// smallest value) to past the largest value and marker.
pub fn bars(title: &str, y_desc: &str, data: &Bars, markers: &[Marker]) -> Result<Rgb, Error> {
    let what = "bar chart";
    let n = data.categories.len();
    if n == 0 || data.series.is_empty() {
        return Err(Error::invalid(what, "no categories or no series"));
    }
    if let Some((label, v)) = data.series.iter().find(|(_, v)| v.len() != n) {
        let message = format!("series {label} has {} values for {n} categories", v.len());
        return Err(Error::invalid(what, message));
    }
    let values = || data.series.iter().flat_map(|(_, v)| v.iter().copied());
    let (lo, hi) = span(values().chain(markers.iter().map(|m| m.at)))
        .ok_or_else(|| Error::invalid(what, "no finite values"))?;
    // Headroom above the tallest bar for the legend.
    let (lo, hi) = (lo.min(0.0), hi.max(0.0) * 1.3 + 1e-12);
    let no_numbers = |_: &f64| String::new();
    let size = (super::SIZE.0, super::SIZE.1 + 20);
    super::picture(what, size, |root| {
        let e = fail(what);
        let f = Frame {
            x_fmt: Some(&no_numbers),
            ..Frame::new(what, title, "", y_desc)
                .x(-0.5, n as f64 - 0.5)
                .y(lo, hi)
        };
        let mut chart = frame(root, &f)?;
        let m = data.series.len() as f64;
        let width = 0.8 / m;
        for (s, (label, v)) in data.series.iter().enumerate() {
            let colour = rgb(s);
            let rects: Vec<_> = v
                .iter()
                .enumerate()
                .filter(|(_, y)| y.is_finite())
                .map(|(c, &y)| {
                    let x = c as f64 - 0.4 + s as f64 * width;
                    Rectangle::new([(x, 0.0), (x + width, y)], colour.filled())
                })
                .collect();
            chart
                .draw_series(rects)
                .map_err(&e)?
                .label(label.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled())
                });
        }
        for (k, mk) in markers.iter().enumerate() {
            let line = ((-0.5, mk.at), (n as f64 - 0.5, mk.at));
            dashed(&mut chart, what, line, marker_rgb(k), &mk.label)?;
        }
        // Each bar as points up its middle, for the legend to keep clear of.
        let columns = data.series.iter().enumerate().flat_map(|(s, (_, v))| {
            v.iter().enumerate().flat_map(move |(c, &y)| {
                let x = c as f64 - 0.4 + (s as f64 + 0.5) * width;
                (1..=10).map(move |k| (x, y * f64::from(k) / 10.0))
            })
        });
        let corner = quiet_corner(columns, (-0.5, n as f64 - 0.5), (lo, hi));
        legend(&mut chart, what, corner)?;
        // The categories' names under their groups, where the numbers would be.
        let font =
            (FAMILY, 13)
                .into_font()
                .color(&BLACK)
                .pos(plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Top,
                ));
        for (c, name) in data.categories.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(c as f64, lo));
            root.draw_text(name, &font, (px, py + 6)).map_err(&e)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::{MARKERS, PALETTE};

    fn has(img: &Rgb, c: [u8; 3]) -> usize {
        img.pixels.chunks(3).filter(|p| *p == c).count()
    }

    #[test]
    fn bars_are_as_tall_as_their_values() {
        let data = Bars {
            categories: vec!["none".into(), "arm".into()],
            series: vec![
                ("≤ 1 mm / 1°".into(), vec![1.0, 0.5]),
                ("≤ 0.5 mm / 0.5°".into(), vec![0.25, f64::NAN]),
            ],
        };
        let goal = Marker {
            at: 0.95,
            label: "95%".into(),
        };
        let img = bars("share", "share of planes", &data, &[goal]).unwrap();
        assert!(has(&img, MARKERS[0]) > 100);
        // Bar areas go with their values: 1.0 + 0.5 against 0.25 (legend swatches aside).
        let (a, b) = (has(&img, PALETTE[0]), has(&img, PALETTE[1]));
        let ratio = a as f64 / b as f64;
        assert!((ratio - 6.0).abs() < 0.8, "{a} {b} {ratio}");
        let bad = Bars {
            series: vec![("x".into(), vec![1.0])],
            ..data.clone()
        };
        assert!(bars("share", "share", &bad, &[]).is_err());
        if let Some(dir) = std::env::var_os("TKA_REPORT_SAMPLES") {
            let d = std::path::Path::new(&dir);
            std::fs::write(d.join("bars.png"), img.to_png("", "").unwrap()).unwrap();
        }
    }
}
