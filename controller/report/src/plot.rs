//! Plots of series for campaigns, error budgets and controller runs: histograms against goal
//! lines (stacked by group), scatter plots against reference lines through the origin, curves
//! over time against limits, grouped bars per category ([`bars`]), and a timeline of states
//! with the causes of the transitions ([`timeline`]).
//!
//! Every plot is drawn the same way: [`picture`] gives a white canvas, [`frame`] its title,
//! axes and mesh, [`dashed`] the goal and limit lines, [`legend`] the key. Goal and limit lines
//! take their colours from [`MARKERS`], data from [`PALETTE`], so a line is never mistaken for
//! a series.

mod bars;
mod timeline;

pub use bars::{Bars, bars};
pub use timeline::{Span, timeline};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::Error;
use crate::font::{self, FAMILY};
use crate::image::Rgb;

/// Picture size of every plot, pixels.
pub const SIZE: (u32, u32) = (760, 420);

/// A vertical or horizontal reference line with its label (a goal, a limit).
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Where, in the axis' unit.
    pub at: f64,
    /// What it is, shown in the legend.
    pub label: String,
}

/// The palette series, groups and bars take their colours from, in order.
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [148, 103, 189],
    [23, 190, 207],
    [140, 86, 75],
    [227, 119, 194],
    [188, 189, 34],
];

/// The colours of goal and limit lines, in order (none of them in [`PALETTE`]).
pub const MARKERS: [[u8; 3]; 4] = [[214, 39, 40], [40, 40, 40], [130, 130, 130], [160, 0, 120]];

pub(crate) fn rgb(k: usize) -> RGBColor {
    let c = PALETTE[k % PALETTE.len()];
    RGBColor(c[0], c[1], c[2])
}

pub(crate) fn marker_rgb(k: usize) -> RGBColor {
    let c = MARKERS[k % MARKERS.len()];
    RGBColor(c[0], c[1], c[2])
}

/// Text of a tick label.
pub(crate) type Ticks<'t> = &'t dyn Fn(&f64) -> String;

/// The drawing area plots draw on.
pub(crate) type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
/// A chart with two linear axes.
pub(crate) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A function from plotters' errors to ours, naming the picture.
pub(crate) fn fail<E: std::fmt::Display>(what: &str) -> impl Fn(E) -> Error + '_ {
    move |e| Error::draw(what, e)
}

/// A white picture of `size` that `draw` fills (the embedded font loaded, the area presented).
pub(crate) fn picture(
    what: &str,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> Result<(), Error>,
) -> Result<Rgb, Error> {
    font::ensure();
    let mut img = Rgb::white(size.0, size.1);
    {
        let root = BitMapBackend::with_buffer(&mut img.pixels, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(fail(what))?;
    }
    Ok(img)
}

/// Title, axes and mesh of a plot.
pub(crate) struct Frame<'t> {
    pub what: &'t str,
    pub title: &'t str,
    pub x_desc: &'t str,
    pub y_desc: &'t str,
    pub x: (f64, f64),
    pub y: (f64, f64),
    /// Room left of the plot for the y labels, pixels.
    pub y_label_px: u32,
    /// Text of the x tick labels (default: the number); given, the x axis is categorical
    /// (no vertical grid lines).
    pub x_fmt: Option<Ticks<'t>>,
    /// Text of the y tick labels and how many (default: the number, about ten).
    pub y_fmt: Option<(Ticks<'t>, usize)>,
    /// Horizontal grid lines (not for rows of states).
    pub y_grid: bool,
}

impl<'t> Frame<'t> {
    pub(crate) fn new(what: &'t str, title: &'t str, x_desc: &'t str, y_desc: &'t str) -> Self {
        Self {
            what,
            title,
            x_desc,
            y_desc,
            x: (0.0, 1.0),
            y: (0.0, 1.0),
            y_label_px: 52,
            x_fmt: None,
            y_fmt: None,
            y_grid: true,
        }
    }

    pub(crate) fn x(mut self, lo: f64, hi: f64) -> Self {
        self.x = (lo, if hi > lo { hi } else { lo + 1.0 });
        self
    }

    pub(crate) fn y(mut self, lo: f64, hi: f64) -> Self {
        self.y = (lo, if hi > lo { hi } else { lo + 1.0 });
        self
    }
}

/// The chart of `f` on `area`: caption, label areas, linear axes, mesh and axis titles.
pub(crate) fn frame<'a, 'b>(area: &'a Area<'b>, f: &Frame<'_>) -> Result<Chart<'a, 'b>, Error> {
    let e = fail(f.what);
    let mut chart = ChartBuilder::on(area)
        .caption(f.title, (FAMILY, 17))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(f.y_label_px)
        .build_cartesian_2d(f.x.0..f.x.1, f.y.0..f.y.1)
        .map_err(&e)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(f.x_desc)
        .y_desc(f.y_desc)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 13))
        .light_line_style(WHITE);
    if let Some(fmt) = f.x_fmt {
        mesh.x_label_formatter(fmt).disable_x_mesh();
    }
    if let Some((fmt, n)) = f.y_fmt {
        mesh.y_label_formatter(fmt).y_labels(n);
    }
    if !f.y_grid {
        mesh.disable_y_mesh();
    }
    mesh.draw().map_err(&e)?;
    Ok(chart)
}

/// A dashed line from `a` to `b` in `colour`, with its legend entry.
pub(crate) fn dashed(
    chart: &mut Chart<'_, '_>,
    what: &str,
    (a, b): ((f64, f64), (f64, f64)),
    colour: RGBColor,
    label: &str,
) -> Result<(), Error> {
    chart
        .draw_series(DashedLineSeries::new(
            vec![a, b],
            8,
            5,
            colour.stroke_width(2),
        ))
        .map_err(fail(what))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], colour.stroke_width(2)));
    Ok(())
}

/// The legend of every labelled series, boxed, at `pos`.
pub(crate) fn legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    what: &str,
    pos: SeriesLabelPosition,
) -> Result<(), Error> {
    chart
        .configure_series_labels()
        .position(pos)
        .label_font((FAMILY, 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(fail(what))
}

/// The legend's corner with the fewest of `points` near it (inside the outer 45% × 40% of
/// the plot), upper right on a tie: the key covers as little data as it can.
pub(crate) fn quiet_corner(
    points: impl Iterator<Item = (f64, f64)>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> SeriesLabelPosition {
    // Upper right, upper left, lower right, lower left.
    let mut n = [0usize; 4];
    for (x, y) in points {
        let (u, v) = ((x - x0) / (x1 - x0), (y - y0) / (y1 - y0));
        let (right, left, upper, lower) = (u > 0.55, u < 0.45, v > 0.6, v < 0.4);
        n[0] += usize::from(right && upper);
        n[1] += usize::from(left && upper);
        n[2] += usize::from(right && lower);
        n[3] += usize::from(left && lower);
    }
    let best = (0..4).min_by_key(|&k| (n[k], k)).unwrap_or(0);
    match best {
        1 => SeriesLabelPosition::UpperLeft,
        2 => SeriesLabelPosition::LowerRight,
        3 => SeriesLabelPosition::LowerLeft,
        _ => SeriesLabelPosition::UpperRight,
    }
}

/// Tick labels of a count: whole numbers only.
pub(crate) fn whole(y: &f64) -> String {
    if (y - y.round()).abs() < 1e-9 {
        format!("{y:.0}")
    } else {
        String::new()
    }
}

pub(crate) fn span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    lo.is_finite().then_some((lo, hi))
}

fn pad((lo, hi): (f64, f64), from_zero: bool) -> (f64, f64) {
    let lo = if from_zero { lo.min(0.0) } else { lo };
    let d = (hi - lo).abs().max(1e-9);
    (
        if from_zero && lo >= 0.0 {
            lo
        } else {
            lo - 0.05 * d
        },
        hi + 0.08 * d,
    )
}

/// A named set of values (one colour of a stacked histogram).
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// Shown in the legend.
    pub label: String,
    /// The values.
    pub values: Vec<f64>,
}

/// A histogram of `values` (y axis "count"); see [`histogram_stacked`].
pub fn histogram(
    title: &str,
    x_desc: &str,
    values: &[f64],
    bins: usize,
    markers: &[Marker],
) -> Result<Rgb, Error> {
    let one = Group {
        label: format!("{} values", values.len()),
        values: values.to_vec(),
    };
    histogram_stacked(title, x_desc, "count", &[one], bins, markers)
}

/// A histogram of every group's values in `bins` equal bins from 0 (or the smallest value, if
/// negative) to past the largest value and every marker, the groups stacked in their colours,
/// each marker a dashed vertical line. `y_desc` names what is counted ("runs", "cycles").
pub fn histogram_stacked(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    groups: &[Group],
    bins: usize,
    markers: &[Marker],
) -> Result<Rgb, Error> {
    let what = "histogram";
    let all = || groups.iter().flat_map(|g| g.values.iter().copied());
    let (lo, hi) = span(all().chain(markers.iter().map(|m| m.at)))
        .ok_or_else(|| Error::invalid(what, "no finite values"))?;
    if span(all()).is_none() {
        return Err(Error::invalid(what, "no finite values"));
    }
    let (lo, hi) = (lo.min(0.0), hi * 1.05 + 1e-12);
    let bins = bins.max(1);
    let width = (hi - lo) / bins as f64;
    // counts[g][k]: group g's values in bin k.
    let counts: Vec<Vec<u32>> = groups
        .iter()
        .map(|g| {
            let mut c = vec![0u32; bins];
            for v in g.values.iter().filter(|v| v.is_finite()) {
                c[(((v - lo) / width) as usize).min(bins - 1)] += 1;
            }
            c
        })
        .collect();
    let tallest = (0..bins)
        .map(|k| counts.iter().map(|c| c[k]).sum::<u32>())
        .max()
        .unwrap_or(1)
        .max(1);
    let top = f64::from(tallest) * 1.15;
    picture(what, SIZE, |root| {
        let mut chart = frame(
            root,
            &Frame {
                y_label_px: 48,
                y_fmt: Some((&whole, 10)),
                ..Frame::new(what, title, x_desc, y_desc)
                    .x(lo, hi)
                    .y(0.0, top)
            },
        )?;
        let mut below = vec![0u32; bins];
        for (g, (group, c)) in groups.iter().zip(&counts).enumerate() {
            let colour = rgb(g);
            let bars: Vec<_> = (0..bins)
                .filter(|&k| c[k] > 0)
                .map(|k| {
                    let a = lo + k as f64 * width;
                    let (y0, y1) = (f64::from(below[k]), f64::from(below[k] + c[k]));
                    Rectangle::new([(a, y0), (a + width, y1)], colour.mix(0.8).filled())
                })
                .collect();
            for k in 0..bins {
                below[k] += c[k];
            }
            chart
                .draw_series(bars)
                .map_err(fail(what))?
                .label(group.label.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled())
                });
        }
        for (k, m) in markers.iter().enumerate() {
            let line = ((m.at, 0.0), (m.at, top));
            dashed(&mut chart, what, line, marker_rgb(k), &m.label)?;
        }
        // Each bar as the points up its middle.
        let bars = (0..bins).flat_map(|k| {
            let x = lo + (k as f64 + 0.5) * width;
            (0..below[k]).map(move |n| (x, f64::from(n) + 0.5))
        });
        let corner = quiet_corner(bars, (lo, hi), (0.0, top));
        legend(&mut chart, what, corner)
    })
}

/// A named set of points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Shown in the legend.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

/// Points of each series against lines y = slope · x through the origin (e.g. y = x and
/// y = 2x), both axes from 0 to the same end (y = x the diagonal).
pub fn scatter(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    slopes: &[(f64, String)],
) -> Result<Rgb, Error> {
    let what = "scatter plot";
    let all = || series.iter().flat_map(|s| s.points.iter());
    let (_, xmax) = span(all().map(|p| p.0)).ok_or_else(|| Error::invalid(what, "no points"))?;
    let (_, ymax) = span(all().map(|p| p.1)).ok_or_else(|| Error::invalid(what, "no points"))?;
    let end = xmax.max(ymax).max(1e-9) * 1.1;
    let (xmax, ymax) = (end, end);
    picture(what, SIZE, |root| {
        let mut chart = frame(
            root,
            &Frame::new(what, title, x_desc, y_desc)
                .x(0.0, xmax)
                .y(0.0, ymax),
        )?;
        for (k, (slope, label)) in slopes.iter().enumerate() {
            let x_end = xmax.min(ymax / slope.max(1e-12));
            let line = ((0.0, 0.0), (x_end, slope * x_end));
            dashed(&mut chart, what, line, marker_rgb(k + 1), label)?;
        }
        for (k, s) in series.iter().enumerate() {
            let c = rgb(k);
            chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 4, c.mix(0.8).filled())),
                )
                .map_err(fail(what))?
                .label(s.label.clone())
                .legend(move |(x, y)| Circle::new((x + 7, y), 4, c.filled()));
        }
        let corner = quiet_corner(all().copied(), (0.0, xmax), (0.0, ymax));
        legend(&mut chart, what, corner)
    })
}

/// Curves over x (time) against horizontal limit lines.
pub fn curves(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    limits: &[Marker],
) -> Result<Rgb, Error> {
    let what = "curve plot";
    let all = || series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = span(all().map(|p| p.0)).ok_or_else(|| Error::invalid(what, "no points"))?;
    let (y0, y1) = pad(
        span(all().map(|p| p.1).chain(limits.iter().map(|m| m.at)))
            .ok_or_else(|| Error::invalid(what, "no points"))?,
        true,
    );
    picture(what, SIZE, |root| {
        let f = Frame {
            y_label_px: 58,
            ..Frame::new(what, title, x_desc, y_desc).x(x0, x1).y(y0, y1)
        };
        let ((x0, x1), y) = (f.x, f.y);
        let mut chart = frame(root, &f)?;
        for (k, s) in series.iter().enumerate() {
            let c = rgb(k);
            // A few points (a rate per angle): a thicker line with each point marked.
            let few = s.points.len() <= 50;
            let width = if few { 2 } else { 1 };
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    c.stroke_width(width),
                ))
                .map_err(fail(what))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2))
                });
            if few {
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled())))
                    .map_err(fail(what))?;
            }
        }
        for (k, m) in limits.iter().enumerate() {
            dashed(
                &mut chart,
                what,
                ((x0, m.at), (x1, m.at)),
                marker_rgb(k),
                &m.label,
            )?;
        }
        let corner = quiet_corner(all().copied(), (x0, x1), y);
        legend(&mut chart, what, corner)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn has(img: &Rgb, c: [u8; 3]) -> usize {
        img.pixels.chunks(3).filter(|p| *p == c).count()
    }

    fn goal() -> Marker {
        Marker {
            at: 1.0,
            label: "goal 1 mm".into(),
        }
    }

    #[test]
    fn the_legend_goes_where_the_data_are_not() {
        let r = (0.0, 1.0);
        let near = |x: f64, y: f64| std::iter::repeat_n((x, y), 3);
        let upper_right = near(0.9, 0.9).chain(near(0.1, 0.1));
        assert!(matches!(
            quiet_corner(upper_right, r, r),
            SeriesLabelPosition::UpperLeft
        ));
        let top = near(0.9, 0.9).chain(near(0.1, 0.9));
        assert!(matches!(
            quiet_corner(top, r, r),
            SeriesLabelPosition::LowerRight
        ));
        assert!(matches!(
            quiet_corner(std::iter::empty(), r, r),
            SeriesLabelPosition::UpperRight
        ));
    }

    #[test]
    fn a_histogram_draws_its_bars_and_its_goal_line() {
        let v: Vec<f64> = (0..50).map(|k| 0.01 * f64::from(k % 7)).collect();
        let h = histogram("e", "error (mm)", &v, 20, &[goal()]).unwrap();
        // The goal line the full height, the bars (blended 80% over white) below it.
        assert!(has(&h, MARKERS[0]) > 100);
        assert!(histogram("e", "x", &[], 10, &[goal()]).is_err());
        assert!(histogram("e", "x", &[f64::NAN], 10, &[]).is_err());
        // Counts are whole: no "2.5 runs" on the axis.
        assert_eq!(
            (whole(&2.0), whole(&2.5), whole(&0.0)),
            ("2".into(), String::new(), "0".into())
        );
    }

    #[test]
    fn a_stacked_histogram_shows_every_group_in_its_colour() {
        let g = |label: &str, at: f64| Group {
            label: label.into(),
            values: vec![at; 10],
        };
        // Solid legend swatches: each group's colour appears at full strength.
        let h = histogram_stacked(
            "planes",
            "mm",
            "runs",
            &[g("distal", 0.2), g("anterior", 0.2), g("tibial", 0.7)],
            10,
            &[goal()],
        )
        .unwrap();
        for c in &PALETTE[..3] {
            assert!(has(&h, *c) > 50, "{c:?}");
        }
        assert_eq!(has(&h, PALETTE[3]), 0);
        // Stacked: anterior's bar sits on distal's in the shared bin, so its lowest row is
        // far above distal's; drawn apart, both stand on the axis.
        let blend = |c: [u8; 3]| c.map(|v| 0.8 * f64::from(v) + 0.2 * 255.0);
        let lowest = |img: &Rgb, c: [u8; 3]| {
            let b = blend(c);
            (0..img.height)
                .rev()
                .find(|&y| {
                    (0..img.width).any(|x| {
                        let p = img.get(x, y);
                        (0..3).all(|i| (f64::from(p[i]) - b[i]).abs() <= 2.0)
                    })
                })
                .unwrap()
        };
        assert!(lowest(&h, PALETTE[1]) + 100 < lowest(&h, PALETTE[0]));
        let apart = histogram_stacked(
            "planes",
            "mm",
            "runs",
            &[g("distal", 0.2), g("anterior", 0.5)],
            10,
            &[],
        )
        .unwrap();
        assert!(lowest(&apart, PALETTE[1]).abs_diff(lowest(&apart, PALETTE[0])) <= 1);
    }

    #[test]
    fn scatter_and_curves_draw_their_points_and_lines() {
        let s = Series {
            label: "femur".into(),
            points: vec![(0.04, 0.06), (0.05, 0.03)],
        };
        let sc = scatter(
            "t",
            "pred",
            "act",
            std::slice::from_ref(&s),
            &[(1.0, "y = x".into()), (2.0, "y = 2x".into())],
        )
        .unwrap();
        assert!(has(&sc, PALETTE[0]) > 20);
        assert!(has(&sc, MARKERS[1]) > 50 && has(&sc, MARKERS[2]) > 50);
        assert!(scatter("t", "p", "a", &[], &[]).is_err());
        let c = curves("f", "t (s)", "N", &[s], &[goal()]).unwrap();
        assert!(has(&c, MARKERS[0]) > 100);
        if let Some(dir) = std::env::var_os("TKA_REPORT_SAMPLES") {
            let d = std::path::Path::new(&dir);
            std::fs::write(d.join("scatter.png"), sc.to_png("", "").unwrap()).unwrap();
            std::fs::write(d.join("curves.png"), c.to_png("", "").unwrap()).unwrap();
        }
    }
}
