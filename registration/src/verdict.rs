//! The verdict: may this registration be used to cut? `valid` (RESULT.json, `FLAG_VALID` on
//! the wire) is the conjunction of the checks below; every failed check is a reason in the
//! result's `warnings` (prefixed `invalid:`), and the figures behind them are in its
//! `validity.evidence`.
//!
//! - **Finite, constrained**: every figure finite and no free direction (the covariance exists).
//! - **Layer fit**: when the envelope stage ([`crate::envelope`]) saw points on a layer, it
//!   found the bone under them within what a layer can explain (else least squares is biased
//!   by an amount nobody knows).
//! - **Residual**: RMS over the inliers at most `max_rms` (1 mm).
//! - **Check points** (`--check-points`): every verification point within
//!   `check_point_tolerance` (1 mm) of the model surface.
//! - **Wrong-minimum detector**, measured on the basin experiment (`tka-sim basin`,
//!   docs/registration.md): a right registration leaves most digitized points on the surface
//!   (`near_share`: the share of *all* points, outliers included, within `near_distance`, or on
//!   the layer the envelope stage found above the bone, [`crate::envelope`]), and
//!   none deep inside the bone, where a digitizer tip cannot be (`inside_share`: the share more
//!   than `inside_depth` inside); and no other minimum the restarts found, far from the answer,
//!   fits the data nearly as well (`rival_ratio`: the rival's trimmed RMS over the answer's;
//!   after the envelope stage every minimum is refitted and scored under the layer model).
//!   A wrong minimum on a near-symmetric surface with a small residual fails the last; a wrong
//!   minimum elsewhere fails the first two.
//! - **Landmark consistency** (registrations from landmarks): the answer within
//!   `max_landmark_angle` (30°) and `max_landmark_distance` (30 mm) of the landmarks' fit, twice
//!   what surgeons' landmarks are off by (10–15°, the paper's section 3).

use crate::protocol::Registration;
use crate::restarts::rival;

/// How far a minimum must be from the answer to be its rival, by default: 2°, radians…
pub const RIVAL_ANGLE: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// …or 2 mm at the data centroid, metres.
pub const RIVAL_DISTANCE: f64 = 2e-3;

/// Thresholds of the verdict. `Default` is what `tka-register register` uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criteria {
    /// Largest RMS over the inliers, metres.
    pub max_rms: f64,
    /// Largest distance of a check point to the surface, metres.
    pub check_point_tolerance: f64,
    /// Points within this distance of the surface count as on it, metres.
    pub near_distance: f64,
    /// Fewest points (share of all, outliers included) on the surface.
    pub min_near_share: f64,
    /// Points deeper than this inside the model count as inside, metres.
    pub inside_depth: f64,
    /// Most points (share of all) inside the model.
    pub max_inside_share: f64,
    /// A rival scoring below this factor × the answer's score makes the answer ambiguous.
    pub min_rival_ratio: f64,
    /// A minimum is a rival when at least this far from the answer: rotation, radians…
    pub rival_angle: f64,
    /// …or translation at the data centroid, metres.
    pub rival_distance: f64,
    /// Largest rotation between the answer and the landmarks' fit, radians: surgeons' landmarks
    /// put a bone within 10–15° (the paper's section 3, its porcine trial), so an answer much
    /// farther than that contradicts them (a wrong minimum, or a landmark picked on the wrong
    /// feature; either way, not to be cut on).
    pub max_landmark_angle: f64,
    /// …and largest translation at the data centroid, metres.
    pub max_landmark_distance: f64,
}

impl Default for Criteria {
    fn default() -> Self {
        Criteria {
            max_rms: 1e-3,
            check_point_tolerance: 1e-3,
            near_distance: 1e-3,
            min_near_share: 0.75,
            inside_depth: 1e-3,
            max_inside_share: 0.05,
            min_rival_ratio: 1.5,
            rival_angle: RIVAL_ANGLE,
            rival_distance: RIVAL_DISTANCE,
            max_landmark_angle: 30f64.to_radians(),
            max_landmark_distance: 30e-3,
        }
    }
}

/// The figures the verdict was drawn from.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Evidence {
    /// RMS over the inliers, mm.
    pub rms_mm: f64,
    /// Share of all points within `near_distance` of the surface.
    pub near_share: f64,
    /// Share of all points more than `inside_depth` inside the model.
    pub inside_share: f64,
    /// Trimmed RMS of the best rival over the answer's (`null` without rivals or restarts).
    pub rival_ratio: Option<f64>,
    /// How far the rival is: rotation, degrees.
    pub rival_angle_deg: Option<f64>,
    /// …and translation at the data centroid, mm.
    pub rival_distance_mm: Option<f64>,
    /// Minima the restarts found.
    pub minima: usize,
    /// Farthest check point from the surface, mm.
    pub check_point_max_mm: Option<f64>,
    /// How far the answer is from the landmarks' fit: rotation, degrees (`null` without
    /// landmarks)…
    pub landmark_angle_deg: Option<f64>,
    /// …and translation at the data centroid, mm.
    pub landmark_distance_mm: Option<f64>,
}

/// Whether the registration may be used, and why not.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// Every check passed.
    pub valid: bool,
    /// One line per failed check.
    pub reasons: Vec<String>,
    /// The figures.
    pub evidence: Evidence,
}

/// Judges `reg`; `check_points` are the verification points' distances to the surface
/// (metres, see [`crate::protocol::check_point_distances`]).
pub fn judge(reg: &Registration, check_points: Option<&[f64]>, c: &Criteria) -> Verdict {
    let n = reg.distances.len().max(1) as f64;
    // On the surface, or on the layer the envelope stage found above it.
    let near_share = reg
        .distances
        .iter()
        .enumerate()
        .filter(|&(i, &d)| d <= c.near_distance || reg.lifted.binary_search(&i).is_ok())
        .count() as f64
        / n;
    let inside_share = reg
        .signed_distances
        .iter()
        .filter(|&&d| d < -c.inside_depth)
        .count() as f64
        / n;
    let centre = reg.diagnostics.centre;
    // The minima are refitted under the layer model when the envelope stage moved the answer.
    let searched = &reg.model_from_data;
    let answer_score = reg
        .minima
        .iter()
        .filter(|m| {
            let (a, d) =
                crate::geometry::transform_difference(&m.model_from_data, searched, &centre);
            a <= c.rival_angle && d <= c.rival_distance
        })
        .map(|m| m.score)
        .fold(f64::INFINITY, f64::min);
    let rival = rival(
        &reg.minima,
        searched,
        &centre,
        c.rival_angle,
        c.rival_distance,
    );
    let (rival_ratio, rival_angle_deg, rival_distance_mm) = match rival {
        Some(r) if answer_score.is_finite() && answer_score > 0.0 => {
            let (a, d) =
                crate::geometry::transform_difference(&r.model_from_data, searched, &centre);
            (
                Some(r.score / answer_score),
                Some(a.to_degrees()),
                Some(d * 1e3),
            )
        }
        _ => (None, None, None),
    };
    let check_point_max = check_points.map(|d| d.iter().copied().fold(0.0, f64::max));
    let landmarks = reg
        .preregistration
        .as_ref()
        .map(|p| crate::geometry::transform_difference(&p.model_from_data, searched, &centre));
    let evidence = Evidence {
        rms_mm: reg.rms * 1e3,
        near_share,
        inside_share,
        rival_ratio,
        rival_angle_deg,
        rival_distance_mm,
        minima: reg.minima.len(),
        check_point_max_mm: check_point_max.map(|v| v * 1e3),
        landmark_angle_deg: landmarks.map(|(a, _)| a.to_degrees()),
        landmark_distance_mm: landmarks.map(|(_, d)| d * 1e3),
    };
    let mut reasons = Vec::new();
    if !(reg.rms.is_finite() && reg.diagnostics.covariance.is_some()) {
        reasons.push("invalid: a figure is not finite or a direction is unconstrained".into());
    }
    if let Some(e) = &reg.envelope
        && !e.applied
        && e.layer_seen
    {
        reasons.push(format!(
            "invalid: points lie on a layer ({:.0}%) but the bone under them was not found (σ {:.2} mm; the layer fit moved {:.1}° / {:.1} mm from least squares): least squares is biased by them",
            e.layer_share * 100.0,
            e.sigma_mm,
            e.moved_deg,
            e.moved_mm
        ));
    }
    if !(reg.rms <= c.max_rms) {
        reasons.push(format!(
            "invalid: RMS {:.3} mm exceeds {:.3} mm",
            reg.rms * 1e3,
            c.max_rms * 1e3
        ));
    }
    if let Some(m) = check_point_max
        && !(m <= c.check_point_tolerance)
    {
        reasons.push(format!(
            "invalid: a check point lies {:.2} mm from the model (tolerance {:.2} mm)",
            m * 1e3,
            c.check_point_tolerance * 1e3
        ));
    }
    if !(near_share >= c.min_near_share) {
        reasons.push(format!(
            "invalid: wrong minimum? only {:.0}% of the points lie within {:.1} mm of the model (need {:.0}%)",
            near_share * 100.0,
            c.near_distance * 1e3,
            c.min_near_share * 100.0
        ));
    }
    if !(inside_share <= c.max_inside_share) {
        reasons.push(format!(
            "invalid: wrong minimum? {:.0}% of the points lie more than {:.1} mm inside the bone (at most {:.0}%)",
            inside_share * 100.0,
            c.inside_depth * 1e3,
            c.max_inside_share * 100.0
        ));
    }
    if let (Some(ratio), Some(a), Some(d)) = (rival_ratio, rival_angle_deg, rival_distance_mm)
        && !(ratio >= c.min_rival_ratio)
    {
        // What to do about it, in surgery: more of the accessible surface, spread along the
        // direction the points constrain least — not the posterior compartment, which no
        // surgeon reaches; a model that covers it can be reduced to what can be digitized.
        let weakest = reg.diagnostics.weakest().map_or(String::new(), |w| {
            format!(" (the weakest direction: {})", w.name)
        });
        reasons.push(format!(
            "invalid: ambiguous: another minimum {a:.1}° / {d:.1} mm away fits nearly as well (score ratio {ratio:.2} < {:.2}); digitize more of the accessible surface, spread wider{weakest}, or register to the model reduced to it (--model-regions)",
            c.min_rival_ratio
        ));
    }
    if let Some((a, d)) = landmarks
        && !(a <= c.max_landmark_angle && d <= c.max_landmark_distance)
    {
        reasons.push(format!(
            "invalid: the answer is {:.1}° / {:.1} mm from the landmarks' fit (at most {:.0}° / {:.0} mm): a wrong minimum or a landmark on the wrong feature; pick the landmarks again",
            a.to_degrees(),
            d * 1e3,
            c.max_landmark_angle.to_degrees(),
            c.max_landmark_distance * 1e3
        ));
    }
    Verdict {
        valid: reasons.is_empty(),
        reasons,
        evidence,
    }
}
