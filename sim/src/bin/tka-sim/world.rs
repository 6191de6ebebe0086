//! The world options shared by `surgery`, `campaign` and `budget`: the world file and the
//! per-source switches (docs/sim.md, "The world file").

use std::path::PathBuf;

use sim::realism::{REALISTIC_WORLD, Source, WorldErrors};

/// Which error sources the simulated operating room has.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldArgs {
    /// The world file: every error source with its literature default and switch.
    #[arg(long, default_value = REALISTIC_WORLD)]
    pub world: PathBuf,
    /// Switch these sources off (comma-separated: ct_model, cartilage, arm, reference).
    #[arg(long, value_delimiter = ',', value_parser = parse_source)]
    pub without: Vec<Source>,
    /// Only these sources on (comma-separated), the others off.
    #[arg(long, value_delimiter = ',', value_parser = parse_source, conflicts_with = "without")]
    pub only: Vec<Source>,
    /// Every source off: the exact world (the CT model is the bone, the arm is its model, the
    /// truth is known), as `tka-sim cut` runs.
    #[arg(long, conflicts_with_all = ["without", "only"])]
    pub exact: bool,
    #[command(flatten)]
    pub instrument: InstrumentArgs,
}

/// What digitizes the bone (`surgery`, `campaign`, `budget`).
#[derive(Debug, Clone, clap::Args)]
pub struct InstrumentArgs {
    /// The digitizing instrument, instead of the world file's `digitizer.instrument`: `faro`,
    /// a calibrated measuring arm; `robot`, the robot's own burr centre, its kinematic error in
    /// the points as in the cut (docs/sim.md, "The world file").
    #[arg(long, value_enum)]
    pub instrument: Option<sim::realism::Instrument>,
}

impl InstrumentArgs {
    /// `w` with the instrument these options name.
    pub fn apply(&self, w: &mut WorldErrors) {
        if let Some(i) = self.instrument {
            w.digitizer.instrument = i;
        }
    }
}

/// Where the digitizing protocol asks for points (`surgery`, `campaign`, `budget`).
#[derive(Debug, Clone, clap::Args)]
pub struct PatternArgs {
    /// `off-cartilage`: uniformly over the accessible regions, off the articular surfaces;
    /// `accessible`: the articular surfaces too [default: off-cartilage when the world has its
    /// cartilage, as every knee has when it is digitized, else accessible (the exact world's
    /// figures); `budget`: off-cartilage for every row] (docs/accuracy.md, "The digitizing
    /// pattern").
    #[arg(long, value_enum)]
    pub pattern: Option<sim::digitizer::Pattern>,
}

impl PatternArgs {
    /// The pattern for a run in `world`.
    pub fn for_world(&self, world: &WorldErrors) -> sim::digitizer::Pattern {
        self.pattern.unwrap_or(if world.cartilage.enabled {
            sim::digitizer::Pattern::OffCartilage
        } else {
            sim::digitizer::Pattern::Accessible
        })
    }
}

fn parse_source(s: &str) -> Result<Source, String> {
    Source::parse(s).ok_or_else(|| {
        let names: Vec<&str> = Source::ALL.iter().map(|s| s.name()).collect();
        format!("unknown source {s:?}; the sources: {}", names.join(", "))
    })
}

impl WorldArgs {
    /// The world these options select.
    pub fn load(&self) -> Result<WorldErrors, sim::Error> {
        let mut w = WorldErrors::load(&self.world)?;
        if self.exact {
            w.set_all(false);
        }
        for s in &self.without {
            w.set(*s, false);
        }
        if !self.only.is_empty() {
            w.set_all(false);
            for s in &self.only {
                w.set(*s, true);
            }
        }
        self.instrument.apply(&mut w);
        Ok(w)
    }
}
