//! Cartilage-like outliers: the one place the digitizer models the sub-millimetre layer a
//! digitizer tip stops on over the articular surfaces, instead of touching the bone under it.
//!
//! A minimal model, for the registration's basin experiment (`tka-sim basin`): of the points
//! that land on an articular surface and are not gross outliers, exactly
//! `round(fraction · count)` — chosen at random from a stream of their own, so that switching
//! cartilage on does not change which points are drawn — are moved outward along the bone's
//! normal by a uniform offset in `offset_m` (default 0.2–1 mm), before the instrument noise.
//!
//! The realistic world ([`CartilageLayer`], `[cartilage]` of the world file, docs/sim.md)
//! generalises it: every articular point touched lands on a cartilage layer of a smoothly
//! varying thickness (about 2 mm), which the tip pierces fully with some probability and
//! otherwise only partly, so the point sits a random 0.5–2 mm off the bone: errors that look
//! like data, not outliers.
//!
//! Articular surfaces, in the CT frame of the default-size bones (docs/bones.md):
//! - femur: region 1 (distal condyles, notch, trochlea, anterior cortex) below z = 35 mm — the
//!   condyles and the trochlea, not the anterior cortex above them;
//! - tibia: region A above z = −7 mm — the plateaus, the eminence and the rim.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::bone::{Bone, region};

/// Femur: articular below this height (CT frame, metres).
pub const FEMUR_ARTICULAR_MAX_Z_M: f64 = 35e-3;
/// Tibia: articular above this height (CT frame, metres).
pub const TIBIA_ARTICULAR_MIN_Z_M: f64 = -7e-3;

/// Cartilage-like outliers on the articular surfaces (off by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cartilage {
    /// Share of the articular, non-outlier points that are offset, 0..=1.
    pub fraction: f64,
    /// Outward offset along the normal, uniform in (min, max), metres.
    pub offset_m: (f64, f64),
}

impl Default for Cartilage {
    /// Off (`fraction` 0); when switched on, 0.2–1 mm.
    fn default() -> Self {
        Self {
            fraction: 0.0,
            offset_m: (0.2e-3, 1e-3),
        }
    }
}

impl Cartilage {
    /// Whether any point is offset.
    pub fn is_on(&self) -> bool {
        self.fraction > 0.0
    }

    /// Why the setting is refused, if it is (the names are the command line's).
    pub fn check(&self) -> Result<(), (&'static str, f64, &'static str)> {
        if !(0.0..=1.0).contains(&self.fraction) {
            return Err(("--cartilage", self.fraction, "a share between 0 and 1"));
        }
        let (lo, hi) = self.offset_m;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi < 0.005) {
            return Err((
                "--cartilage-max-mm",
                hi * 1e3,
                "need 0 <= min <= max < 5 mm",
            ));
        }
        Ok(())
    }
}

/// Whether a surface point (CT frame) of region `code` lies on an articular surface of `kind`.
pub fn is_articular(kind: Bone, p_ct: &Point3<f64>, code: u8) -> bool {
    match kind {
        Bone::Femur => code == region::FEMUR_DISTAL_ANTERIOR && p_ct.z <= FEMUR_ARTICULAR_MAX_Z_M,
        Bone::Tibia => code == region::TIBIA_A && p_ct.z >= TIBIA_ARTICULAR_MIN_Z_M,
    }
}

/// The realistic cartilage layer on the articular surfaces (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartilageLayer {
    /// Mean thickness on the femoral condyles and trochlea, mm.
    pub femur_thickness_mm: f64,
    /// Mean thickness on the tibial plateaus, mm.
    pub tibia_thickness_mm: f64,
    /// Relative variation of the thickness (a smooth field of this relative σ), 0..1.
    pub thickness_variation: f64,
    /// Correlation length of the thickness field, mm.
    pub correlation_mm: f64,
    /// Probability that the tip pierces the layer down to the bone.
    pub pierce_probability: f64,
    /// Otherwise the tip goes through a share `u` of the layer, `u` uniform in this range: the
    /// point sits `t · (1 − u)` off the bone.
    pub pierced_share: (f64, f64),
}

impl Default for CartilageLayer {
    /// The literature defaults (docs/sim.md): 2 mm ± 25%, pierced fully 30% of the time,
    /// otherwise 10–60% of the way.
    fn default() -> Self {
        Self {
            femur_thickness_mm: 2.0,
            tibia_thickness_mm: 2.0,
            thickness_variation: 0.25,
            correlation_mm: 10.0,
            pierce_probability: 0.3,
            pierced_share: (0.1, 0.6),
        }
    }
}

impl CartilageLayer {
    /// Mean thickness on `kind`, metres.
    pub fn thickness_m(&self, kind: Bone) -> f64 {
        1e-3 * match kind {
            Bone::Femur => self.femur_thickness_mm,
            Bone::Tibia => self.tibia_thickness_mm,
        }
    }

    /// Why the setting is refused, if it is (the names are the world file's).
    pub fn check(&self) -> Result<(), (&'static str, f64, &'static str)> {
        for (name, v) in [
            ("cartilage.femur_thickness_mm", self.femur_thickness_mm),
            ("cartilage.tibia_thickness_mm", self.tibia_thickness_mm),
        ] {
            if !(v.is_finite() && (0.0..5.0).contains(&v)) {
                return Err((name, v, "must be in 0..5 mm"));
            }
        }
        if !(0.0..1.0).contains(&self.thickness_variation) {
            return Err((
                "cartilage.thickness_variation",
                self.thickness_variation,
                "a share between 0 and 1",
            ));
        }
        if !(self.correlation_mm.is_finite() && self.correlation_mm >= 1.0) {
            return Err((
                "cartilage.correlation_mm",
                self.correlation_mm,
                "at least 1 mm",
            ));
        }
        if !(0.0..=1.0).contains(&self.pierce_probability) {
            return Err((
                "cartilage.pierce_probability",
                self.pierce_probability,
                "a probability between 0 and 1",
            ));
        }
        let (lo, hi) = self.pierced_share;
        if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
            return Err(("cartilage.pierced_share", hi, "need 0 <= min <= max <= 1"));
        }
        Ok(())
    }
}
