//! A state timeline: one row per state, a bar where it held, the transitions numbered at their
//! time and their causes listed under the plot.

use plotters::prelude::*;

use super::{Frame, fail, frame, rgb, span};
use crate::Error;
use crate::font::FAMILY;
use crate::image::Rgb;

/// One interval of a state timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    /// Start, s.
    pub from_s: f64,
    /// End, s.
    pub to_s: f64,
    /// The state's name (one row per distinct name, in order of first appearance).
    pub state: String,
}

/// A state timeline: one row per state, a bar where it held, and the transitions' causes
/// listed under the plot, numbered at their time.
pub fn timeline(title: &str, spans: &[Span], causes: &[(f64, String)]) -> Result<Rgb, Error> {
    let what = "timeline";
    let mut rows: Vec<&str> = Vec::new();
    for s in spans {
        if !rows.contains(&s.state.as_str()) {
            rows.push(&s.state);
        }
    }
    let (x0, x1) = span(spans.iter().flat_map(|s| [s.from_s, s.to_s]))
        .ok_or_else(|| Error::invalid(what, "no spans"))?;
    let shown = causes.len().min(14);
    let height = 90 + 26 * rows.len() as u32 + 17 * shown as u32 + 40;
    let size = (super::SIZE.0 + 140, height.max(240));
    let names: Vec<String> = rows.iter().map(|s| (*s).to_owned()).collect();
    let row_name = |y: &f64| {
        let k = y.floor();
        if (y - k - 0.5).abs() < 0.26 && k >= 0.0 && (k as usize) < names.len() {
            names[names.len() - 1 - k as usize].clone()
        } else {
            String::new()
        }
    };
    super::picture(what, size, |root| {
        let e = fail(what);
        let (top, bottom) = root.split_vertically(70 + 26 * rows.len() as u32 + 40);
        let n = rows.len() as f64;
        let f = Frame {
            y_label_px: 130,
            y_fmt: Some((&row_name, rows.len() * 2 + 1)),
            y_grid: false,
            ..Frame::new(what, title, "time (s)", "").x(x0, x1).y(0.0, n)
        };
        let (x0, x1) = f.x;
        let mut chart = frame(&top, &f)?;
        for s in spans {
            let r = rows.iter().position(|x| *x == s.state).unwrap_or(0);
            let y = n - 1.0 - r as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (s.from_s, y + 0.15),
                        (s.to_s.max(s.from_s + (x1 - x0) * 0.002), y + 0.85),
                    ],
                    rgb(r).filled(),
                )))
                .map_err(&e)?;
        }
        let font = (FAMILY, 12).into_font().color(&BLACK);
        for (k, (t, _)) in causes.iter().take(shown).enumerate() {
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{}", k + 1),
                    (*t, n - 0.05),
                    font.clone(),
                )))
                .map_err(&e)?;
        }
        for (k, (t, cause)) in causes.iter().take(shown).enumerate() {
            let line = format!("{}. {t:.3} s: {cause}", k + 1);
            bottom
                .draw_text(&line, &font, (20, 4 + 17 * k as i32))
                .map_err(&e)?;
        }
        if causes.len() > shown {
            let line = format!("… and {} more (see the table)", causes.len() - shown);
            bottom
                .draw_text(&line, &font, (20, 4 + 17 * shown as i32))
                .map_err(&e)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::PALETTE;

    #[test]
    fn a_timeline_draws_a_row_per_state() {
        let spans = vec![
            Span {
                from_s: 0.0,
                to_s: 2.0,
                state: "Idle".into(),
            },
            Span {
                from_s: 2.0,
                to_s: 9.0,
                state: "Cutting".into(),
            },
        ];
        let t = timeline("modes", &spans, &[(2.0, "start".into())]).unwrap();
        let has = |c: [u8; 3]| t.pixels.chunks(3).filter(|p| *p == c).count();
        assert!(has(PALETTE[0]) > 100 && has(PALETTE[1]) > 100);
        assert_eq!(has(PALETTE[2]), 0);
        assert!(timeline("modes", &[], &[]).is_err());
    }
}
