//! The error sources of a real operating room (issue 13 §1), read from a world file
//! (`data/worlds/realistic.toml`, documented in docs/sim.md): the CT model is not the bone
//! ([`ct`]), cartilage over the articular surfaces ([`crate::digitizer::cartilage`]), the
//! digitizer's noise, the arm is not its kinematic model ([`arm`]), and the truth known only
//! through five fiducials ([`reference`]).
//!
//! Every source has an `enabled` switch; [`WorldErrors::exact`] (all off) is the world every
//! figure came from before: the true bone is the CT model, the arm is its model, the truth is
//! known. `tka-sim surgery` and `campaign` load the realistic world by default, `tka-sim cut`
//! keeps the exact one. Each source draws from its own seeded stream, so switching one on does
//! not change what the others draw.

pub mod arm;
pub mod ct;
pub mod field;
pub mod reference;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::digitizer::cartilage::CartilageLayer;
use crate::error::Error;

/// The bundled realistic world, relative to the repository root.
pub const REALISTIC_WORLD: &str = "data/worlds/realistic.toml";

/// One error source, as the budget and the command lines name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The CT model differs from the true bone (surface field and slice staircase).
    CtModel,
    /// Cartilage over the articular surfaces, partly pierced by the digitizer's tip.
    Cartilage,
    /// The arm's DH and joint-offset errors, joint compliance and backlash.
    Arm,
    /// The truth known only through five fiducials touched with the digitizer.
    Reference,
}

impl Source {
    /// Every source, in the budget's order.
    pub const ALL: [Source; 4] = [
        Source::CtModel,
        Source::Cartilage,
        Source::Arm,
        Source::Reference,
    ];

    /// Its name (the world file's section, the budget's `source`).
    pub fn name(self) -> &'static str {
        match self {
            Source::CtModel => "ct_model",
            Source::Cartilage => "cartilage",
            Source::Arm => "arm",
            Source::Reference => "reference",
        }
    }

    /// The source of a name.
    pub fn parse(name: &str) -> Option<Source> {
        Source::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// `[ct_model]`: the CT-derived model differs from the true bone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CtModelError {
    /// On or off.
    pub enabled: bool,
    /// RMS of the smooth random normal offset field over the model's vertices, mm.
    pub rms_mm: f64,
    /// Correlation length of the field (Gaussian kernel), mm.
    pub correlation_mm: f64,
    /// Slice spacing of the staircase along the scan axis (CT z), mm; 0: none.
    pub slice_mm: f64,
}

impl CtModelError {
    /// What a registration is told of this model's accuracy, mm: the field's RMS with the
    /// staircase's share (slice/√24: slice/√12 on a surface oblique to the scan axis, about
    /// half of that variance on average), and the field's correlation length.
    pub fn declared_mm(&self) -> (f64, f64) {
        (
            self.rms_mm.hypot(self.slice_mm / 24f64.sqrt()),
            self.correlation_mm,
        )
    }
}

/// `[digitizer]`: the instrument (the paper's FARO arm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DigitizerNoise {
    /// 95% of the 3D errors below this, mm (the FARO 806: 0.30 mm).
    pub noise_95_mm: f64,
    /// What touches the points (absent: the FARO arm).
    #[serde(default)]
    pub instrument: Instrument,
}

/// What digitizes the bone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Instrument {
    /// A calibrated measuring arm (the paper's FARO): its noise only; the robot's kinematic
    /// error is in the cut, not in the points.
    #[default]
    Faro,
    /// The robot itself, its burr centre as the probe tip: every point and landmark is read
    /// through the nominal model at the joints the true arm touches it with
    /// ([`arm::robot_reading`]), so the arm's kinematic error is in the points too — the same
    /// error the cut is made with.
    Robot,
}

/// `[arm]`: the simulated Puma 560 is not the controller's nominal model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmErrors {
    /// On or off.
    pub enabled: bool,
    /// The calibrated residual: RMS burr position error of the nominal model over the
    /// workspace around the knee, mm (the DH errors are drawn, then scaled to it).
    pub residual_rms_mm: f64,
    /// Relative spread of the DH length errors (a, d), mm.
    pub length_sigma_mm: f64,
    /// Spread of the twist errors (α), degrees.
    pub twist_sigma_deg: f64,
    /// Spread of the joint offset errors, degrees.
    pub joint_offset_sigma_deg: f64,
    /// Joint compliance, rad/(N·m), per joint.
    pub compliance_rad_per_nm: [f64; 6],
    /// Backlash (dead band, full width), degrees, per joint.
    pub backlash_deg: [f64; 6],
    /// Lateral compliance of the burr on its shaft and handpiece, at the burr centre, mm/N:
    /// the burr gives under the force across its axis (0 or absent: rigid).
    #[serde(default)]
    pub burr_compliance_mm_per_n: f64,
    /// Compliance of the bone's fixation (pins, leg holder) under the force the burr puts on
    /// the bone, mm/N (0 or absent: rigid).
    #[serde(default)]
    pub fixation_compliance_mm_per_n: f64,
}

/// `[reference]`: the truth known through the fiducials, as in the paper's trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceErrors {
    /// On or off.
    pub enabled: bool,
    /// Localisation error of a fiducial in the CT, σ per axis, mm.
    pub ct_sigma_mm: f64,
}

/// `[cartilage]`: see [`CartilageLayer`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartilageSection {
    /// On or off.
    pub enabled: bool,
    /// The layer.
    #[serde(flatten)]
    pub layer: CartilageLayer,
}

/// A world file: every error source with its switch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldErrors {
    /// The CT model error.
    pub ct_model: CtModelError,
    /// Cartilage.
    pub cartilage: CartilageSection,
    /// The digitizer.
    pub digitizer: DigitizerNoise,
    /// The arm.
    pub arm: ArmErrors,
    /// The reference.
    pub reference: ReferenceErrors,
}

impl Default for WorldErrors {
    /// The realistic world's values with every source off: [`WorldErrors::exact`].
    fn default() -> Self {
        Self::exact()
    }
}

impl WorldErrors {
    /// The literature defaults of `data/worlds/realistic.toml`, every source on.
    pub fn realistic() -> Self {
        Self {
            ct_model: CtModelError {
                enabled: true,
                rms_mm: 0.4,
                correlation_mm: 10.0,
                slice_mm: 1.0,
            },
            cartilage: CartilageSection {
                enabled: true,
                layer: CartilageLayer::default(),
            },
            digitizer: DigitizerNoise {
                noise_95_mm: 0.30,
                instrument: Instrument::Faro,
            },
            arm: ArmErrors {
                enabled: true,
                residual_rms_mm: 0.3,
                length_sigma_mm: 0.3,
                twist_sigma_deg: 0.05,
                joint_offset_sigma_deg: 0.1,
                compliance_rad_per_nm: [1e-5, 1e-5, 1e-5, 3e-5, 3e-5, 3e-5],
                backlash_deg: [0.02; 6],
                burr_compliance_mm_per_n: 0.02,
                fixation_compliance_mm_per_n: 0.01,
            },
            reference: ReferenceErrors {
                enabled: true,
                ct_sigma_mm: 0.08,
            },
        }
    }

    /// Every source off: the exact world (today's figures).
    pub fn exact() -> Self {
        let mut w = Self::realistic();
        w.set_all(false);
        w
    }

    /// Reads and checks a world file; errors name the file, line and field.
    pub fn load(path: &Path) -> Result<Self, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let w: WorldErrors = toml::from_str(&text)
            .map_err(|e| Error::Setup(format!("{}: {}", path.display(), describe(&text, &e))))?;
        w.check()
            .map_err(|(field, why)| Error::Setup(format!("{}: {field}: {why}", path.display())))?;
        Ok(w)
    }

    /// Whether `s` is on.
    pub fn is_on(&self, s: Source) -> bool {
        match s {
            Source::CtModel => self.ct_model.enabled,
            Source::Cartilage => self.cartilage.enabled,
            Source::Arm => self.arm.enabled,
            Source::Reference => self.reference.enabled,
        }
    }

    /// Switches `s` on or off.
    pub fn set(&mut self, s: Source, on: bool) {
        match s {
            Source::CtModel => self.ct_model.enabled = on,
            Source::Cartilage => self.cartilage.enabled = on,
            Source::Arm => self.arm.enabled = on,
            Source::Reference => self.reference.enabled = on,
        }
    }

    /// Switches every source on or off.
    pub fn set_all(&mut self, on: bool) {
        for s in Source::ALL {
            self.set(s, on);
        }
    }

    /// The same world with only `s` on.
    #[must_use]
    pub fn only(mut self, s: Source) -> Self {
        self.set_all(false);
        self.set(s, true);
        self
    }

    /// The sources that are on, by name.
    pub fn on_names(&self) -> Vec<&'static str> {
        Source::ALL
            .into_iter()
            .filter(|s| self.is_on(*s))
            .map(Source::name)
            .collect()
    }

    /// Why a value is refused: (field, reason).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let c = &self.ct_model;
        let range = |field, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err((field, format!("{v} is outside {lo}..={hi}")))
            }
        };
        range("ct_model.rms_mm", c.rms_mm, 0.0, 3.0)?;
        range("ct_model.correlation_mm", c.correlation_mm, 1.0, 100.0)?;
        range("ct_model.slice_mm", c.slice_mm, 0.0, 5.0)?;
        self.cartilage
            .layer
            .check()
            .map_err(|(f, v, why)| (f, format!("{v}: {why}")))?;
        range(
            "digitizer.noise_95_mm",
            self.digitizer.noise_95_mm,
            0.0,
            5.0,
        )?;
        let a = &self.arm;
        range("arm.residual_rms_mm", a.residual_rms_mm, 0.0, 10.0)?;
        range("arm.length_sigma_mm", a.length_sigma_mm, 0.0, 10.0)?;
        range("arm.twist_sigma_deg", a.twist_sigma_deg, 0.0, 2.0)?;
        range(
            "arm.joint_offset_sigma_deg",
            a.joint_offset_sigma_deg,
            0.0,
            2.0,
        )?;
        for &v in &a.compliance_rad_per_nm {
            range("arm.compliance_rad_per_nm", v, 0.0, 1e-3)?;
        }
        for &v in &a.backlash_deg {
            range("arm.backlash_deg", v, 0.0, 1.0)?;
        }
        range(
            "arm.burr_compliance_mm_per_n",
            a.burr_compliance_mm_per_n,
            0.0,
            1.0,
        )?;
        range(
            "arm.fixation_compliance_mm_per_n",
            a.fixation_compliance_mm_per_n,
            0.0,
            1.0,
        )?;
        range(
            "reference.ct_sigma_mm",
            self.reference.ct_sigma_mm,
            0.0,
            2.0,
        )?;
        Ok(())
    }
}

/// A TOML error with its line and column.
fn describe(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("line {line}: {}", e.message())
        }
        None => e.message().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bundled_world_is_the_realistic_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/worlds/realistic.toml");
        assert_eq!(WorldErrors::load(&path).unwrap(), WorldErrors::realistic());
    }

    #[test]
    fn a_bad_field_is_named_with_its_line() {
        let dir = std::env::temp_dir().join(format!("tka-world-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("w.toml");
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/worlds/realistic.toml"),
        )
        .unwrap()
        .replace("rms_mm = 0.4", "rms_mm = -1.0");
        std::fs::write(&path, text).unwrap();
        let e = WorldErrors::load(&path).unwrap_err().to_string();
        assert!(e.contains("ct_model.rms_mm"), "{e}");
        std::fs::write(&path, "[ct_model]\nenabled = true\nrms = 1\n").unwrap();
        let e = WorldErrors::load(&path).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("rms"), "{e}");
    }

    #[test]
    fn a_world_file_of_before_the_burr_and_fixation_keeps_them_rigid() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/worlds/realistic.toml"),
        )
        .unwrap();
        let old: String = text
            .lines()
            .filter(|l| !l.starts_with("burr_compliance") && !l.starts_with("fixation_compliance"))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(old, text);
        let w: WorldErrors = toml::from_str(&old).unwrap();
        assert_eq!(w.arm.burr_compliance_mm_per_n, 0.0);
        assert_eq!(w.arm.fixation_compliance_mm_per_n, 0.0);
        let new: WorldErrors = toml::from_str(&text).unwrap();
        assert_eq!(new.arm.burr_compliance_mm_per_n, 0.02);
    }

    #[test]
    fn only_switches_the_others_off() {
        let w = WorldErrors::realistic().only(Source::Arm);
        assert_eq!(w.on_names(), vec!["arm"]);
        assert_eq!(WorldErrors::exact().on_names(), Vec::<&str>::new());
        for s in Source::ALL {
            assert_eq!(Source::parse(s.name()), Some(s));
        }
    }
}
