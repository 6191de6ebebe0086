//! The intraoperative digitizer (the paper's FARO arm, calibrated to the robot base): points
//! touched on the exposed bone, in the robot frame, with the instrument's noise, outliers off the
//! bone (cartilage and soft tissue), and the four preregistration landmarks with a picking error.
//!
//! The points themselves — area-uniform samples moved onto the exact surface, the outliers, the
//! instrument noise and its χ constant — are the laboratory's one digitizer
//! ([`tka_lab::digitizer`]), on this simulator's bones ([`Digitizer`] is its
//! [`Touchable`]); the landmarks and the cartilage are added here.
//!
//! The bone is placed in the robot frame by a true `robot_from_ct`; everything the registration
//! may not know (that pose, the true surface points, which points are outliers, where the
//! landmarks were really touched) is kept in [`DigitizedCase`] for scoring. Seeded: the same
//! bone, pose, configuration and seed give the same case, bit for bit.

pub mod cartilage;
mod files;

pub use cartilage::Cartilage;
pub use files::{read_pose, write_case};

use crate::bone::BoneRegions;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tka_lab::digitizer::{DigitizerOptions, Regions, Touchable, gaussian};

use crate::bone::mesh::{TriMesh, bone_surface};
use crate::bone::{Bone, BoneError, BoneShape, region};

/// √(χ²₃ at 95%) = 2.795 483 482 915 108: "0.3 mm at 95%" means σ = 0.3 / 2.7955 = 0.1073 mm
/// per axis. The one definition is the laboratory's digitizer's.
pub use tka_lab::digitizer::CHI3_95;

/// What to digitize and how badly.
#[derive(Debug, Clone, PartialEq)]
pub struct DigitizerConfig {
    /// Number of surface points.
    pub points: usize,
    /// Region codes to sample (see [`crate::bone::region`]); empty means the accessible ones.
    pub regions: Vec<u8>,
    /// Instrument noise: 95% of 3D error magnitudes are below this, metres.
    pub noise_95_m: f64,
    /// Share of the points that are outliers, 0..=1 (exactly `round(share · points)` of them).
    pub outlier_fraction: f64,
    /// Outliers lie this far outside the bone along its normal, uniformly, metres (min, max).
    pub outlier_offset_m: (f64, f64),
    /// RMS distance along the surface between a touched landmark and the planned one, metres.
    pub landmark_error_m: f64,
    /// Cartilage-like sub-millimetre outliers on the articular surfaces (off by default; see
    /// [`cartilage`]).
    pub cartilage: Cartilage,
    /// The realistic cartilage layer (`None`: off; see [`cartilage::CartilageLayer`]).
    pub cartilage_layer: Option<cartilage::CartilageLayer>,
    /// Where on the regions the points are taken.
    pub pattern: Pattern,
    /// Seed of the random stream.
    pub seed: u64,
}

/// Where on the sampled regions the digitizing protocol asks for points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Pattern {
    /// Uniformly by area over the regions (the articular surfaces included).
    #[default]
    Accessible,
    /// The same, but off the articular surfaces ([`cartilage::is_articular`]): no point is
    /// taken where cartilage can lift it off the bone. Every TKA knee has its cartilage when it
    /// is digitized; where the layer cannot be told from the model's own error, the points on
    /// it bias the fit by an amount nothing in the data shows (docs/accuracy.md, "The
    /// digitizing pattern"). What `tka-sim surgery`, `campaign` and `budget` use by default.
    OffCartilage,
}

impl Default for DigitizerConfig {
    /// 200 points over the accessible regions, 0.3 mm at 95%, 10% outliers 2–6 mm off the
    /// bone, landmarks picked 2 mm RMS from where they were planned, seed 1.
    fn default() -> Self {
        Self {
            points: 200,
            regions: Vec::new(),
            noise_95_m: 0.3e-3,
            outlier_fraction: 0.1,
            outlier_offset_m: (2e-3, 6e-3),
            landmark_error_m: 2e-3,
            cartilage: Cartilage::default(),
            cartilage_layer: None,
            pattern: Pattern::Accessible,
            seed: 1,
        }
    }
}

impl DigitizerConfig {
    /// Per-axis standard deviation of the instrument noise, metres.
    pub fn sigma_m(&self) -> f64 {
        self.noise_95_m / CHI3_95
    }

    /// The regions that will be sampled for `kind` (the accessible ones when none are given).
    pub fn regions_for(&self, kind: Bone) -> Vec<u8> {
        if self.regions.is_empty() {
            kind.accessible_regions().to_vec()
        } else {
            self.regions.clone()
        }
    }

    /// Checks every field; the error names the parameter as on the command line.
    pub fn validate(&self, kind: Bone) -> Result<(), BoneError> {
        let bad = |name, value: f64, reason| {
            Err(BoneError::Parameter {
                name,
                value,
                reason,
            })
        };
        if self.points == 0 {
            return bad("--points", 0.0, "at least one point");
        }
        if !(self.noise_95_m.is_finite() && (0.0..0.01).contains(&self.noise_95_m)) {
            return bad("--noise-mm", self.noise_95_m * 1e3, "must be in 0..10 mm");
        }
        if !(0.0..=1.0).contains(&self.outlier_fraction) {
            return bad(
                "--outliers",
                self.outlier_fraction,
                "a share between 0 and 1",
            );
        }
        let (lo, hi) = self.outlier_offset_m;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi < 0.05) {
            return bad("--outlier-max-mm", hi * 1e3, "need 0 <= min <= max < 50 mm");
        }
        if !(self.landmark_error_m.is_finite() && (0.0..0.02).contains(&self.landmark_error_m)) {
            return bad(
                "--landmark-error-mm",
                self.landmark_error_m * 1e3,
                "must be in 0..20 mm",
            );
        }
        if let Err((name, value, reason)) = self.cartilage.check() {
            return bad(name, value, reason);
        }
        if let Some(Err((name, value, reason))) = self.cartilage_layer.map(|l| l.check()) {
            return bad(name, value, reason);
        }
        for &code in &self.regions {
            if !kind.region_codes().contains(&code) {
                let valid = kind
                    .region_codes()
                    .iter()
                    .map(u8::to_string)
                    .collect::<Vec<_>>()
                    .join(",");
                return Err(BoneError::UnknownRegion {
                    code,
                    bone: kind.name(),
                    valid,
                });
            }
        }
        Ok(())
    }
}

/// One preregistration landmark as digitized.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigitizedLandmark {
    /// Anatomical name.
    pub name: &'static str,
    /// Where it was planned on the model (CT frame): the model landmark.
    pub model_ct_m: Point3<f64>,
    /// Where the surgeon actually touched the bone (CT frame, on the surface).
    pub touched_ct_m: Point3<f64>,
    /// What the digitizer reported (robot frame, with the instrument noise).
    pub data_robot_m: Point3<f64>,
}

/// A digitized bone: what the registration gets, and the truth to score it against.
#[derive(Debug, Clone, PartialEq)]
pub struct DigitizedCase {
    /// Which bone.
    pub bone: Bone,
    /// The true pose of the bone.
    pub robot_from_ct: Isometry3<f64>,
    /// The digitized surface points (robot frame, metres): the registration's data.
    pub points_robot_m: Vec<Point3<f64>>,
    /// For each point, the true surface point it was taken at (CT frame).
    pub surface_ct_m: Vec<Point3<f64>>,
    /// For each point, its region.
    pub point_regions: Vec<u8>,
    /// Indices of the outliers (ascending).
    pub outliers: Vec<usize>,
    /// Indices of the cartilage-like outliers (ascending; empty unless
    /// [`DigitizerConfig::cartilage`] is on).
    pub cartilage: Vec<usize>,
    /// The four landmarks.
    pub landmarks: [DigitizedLandmark; 4],
    /// The bone's fiducials (CT frame), the reference for registration errors.
    pub fiducials_ct_m: [Point3<f64>; 5],
}

impl DigitizedCase {
    /// The fiducials in the robot frame (through the true pose).
    pub fn fiducials_robot_m(&self) -> [Point3<f64>; 5] {
        self.fiducials_ct_m.map(|f| self.robot_from_ct * f)
    }
}

/// A digitizer for one bone: its surface, split by region, ready to sample. It owns the bone
/// or borrows it (`Digitizer::new(&femur)`: references to shapes are shapes).
#[derive(Debug, Clone)]
pub struct Digitizer<B: BoneShape> {
    bone: B,
    mesh: TriMesh,
    triangle_regions: Vec<u8>,
    /// The same, with the articular triangles' region 0 (nowhere): [`Pattern::OffCartilage`].
    off_cartilage_regions: Vec<u8>,
}

/// Resolution of the sampling mesh; samples are then moved onto the exact surface.
const SAMPLING_MESH_M: f64 = 1e-3;

impl<B: BoneShape> Digitizer<B> {
    /// Prepares to digitize `bone` (meshes its surface once, about 0.1 s).
    pub fn new(bone: B) -> Self {
        let mesh = bone_surface(&bone, SAMPLING_MESH_M);
        let triangle_regions: Vec<u8> = mesh
            .triangles
            .iter()
            .map(|t| bone.region(&mesh.centroid(t)))
            .collect();
        let kind = bone.kind();
        let off_cartilage_regions = mesh
            .triangles
            .iter()
            .zip(&triangle_regions)
            .map(|(t, &r)| {
                if cartilage::is_articular(kind, &mesh.centroid(t), r) {
                    region::NONE
                } else {
                    r
                }
            })
            .collect();
        Self {
            bone,
            mesh,
            triangle_regions,
            off_cartilage_regions,
        }
    }

    /// The bone being digitized.
    pub fn bone(&self) -> &B {
        &self.bone
    }

    /// Digitizes the bone placed at `robot_from_ct`.
    pub fn digitize(
        &self,
        robot_from_ct: &Isometry3<f64>,
        config: &DigitizerConfig,
    ) -> Result<DigitizedCase, BoneError> {
        let kind = self.bone.kind();
        config.validate(kind)?;
        let regions = config.regions_for(kind);
        // One stream per bone, so the femur and the tibia of one seed are independent.
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(match kind {
            Bone::Femur => 1,
            Bone::Tibia => 2,
        });
        let sigma = config.sigma_m();

        // The surface points, their outliers and the instrument noise: the one digitizer.
        let options = DigitizerOptions {
            count: config.points,
            regions: Regions::ByArea(regions),
            noise_sigma: sigma,
            outlier_fraction: config.outlier_fraction,
            outlier_offset: config.outlier_offset_m,
        };
        let view = PatternView {
            digitizer: self,
            triangle_regions: match config.pattern {
                Pattern::Accessible => &self.triangle_regions,
                Pattern::OffCartilage => &self.off_cartilage_regions,
            },
        };
        let drawn = tka_lab::digitizer::digitize(&view, robot_from_ct, &options, &mut rng)
            .map_err(|_| BoneError::EmptyRegions { bone: kind.name() })?;
        let outliers = drawn.outlier_indices();
        let is_outlier = drawn.outlier;
        let mut points_robot_m = drawn.points;
        let surface_ct_m = drawn.surface;
        let point_regions = drawn.regions;

        let mut cartilage = self.add_cartilage(
            robot_from_ct,
            config,
            &is_outlier,
            &surface_ct_m,
            &point_regions,
            &mut points_robot_m,
        );
        if let Some(layer) = &config.cartilage_layer {
            let on_layer = self.add_cartilage_layer(
                robot_from_ct,
                layer,
                config.seed,
                &is_outlier,
                &surface_ct_m,
                &point_regions,
                &mut points_robot_m,
            );
            cartilage.extend(on_layer);
            cartilage.sort_unstable();
            cartilage.dedup();
        }

        let landmarks = self.bone.landmarks().map(|l| {
            let touched = self.pick(&mut rng, &l.point_m, config.landmark_error_m);
            DigitizedLandmark {
                name: l.name,
                model_ct_m: l.point_m,
                touched_ct_m: touched,
                data_robot_m: robot_from_ct * touched + gaussian(&mut rng, sigma),
            }
        });

        Ok(DigitizedCase {
            bone: kind,
            robot_from_ct: *robot_from_ct,
            points_robot_m,
            surface_ct_m,
            point_regions,
            outliers,
            cartilage,
            landmarks,
            fiducials_ct_m: *self.bone.fiducials_m(),
        })
    }

    /// Moves the cartilage-like outliers (see [`cartilage`]) outward and returns their indices.
    /// Its own random stream: the other points and the landmarks are as without cartilage.
    fn add_cartilage(
        &self,
        robot_from_ct: &Isometry3<f64>,
        config: &DigitizerConfig,
        is_outlier: &[bool],
        surface_ct_m: &[Point3<f64>],
        point_regions: &[u8],
        points_robot_m: &mut [Point3<f64>],
    ) -> Vec<usize> {
        let c = config.cartilage;
        if !c.is_on() {
            return Vec::new();
        }
        let kind = self.bone.kind();
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(match kind {
            Bone::Femur => 3,
            Bone::Tibia => 4,
        });
        let mut candidates: Vec<usize> = (0..surface_ct_m.len())
            .filter(|&i| {
                !is_outlier[i] && cartilage::is_articular(kind, &surface_ct_m[i], point_regions[i])
            })
            .collect();
        let k = ((c.fraction * candidates.len() as f64).round() as usize).min(candidates.len());
        for i in 0..k {
            let j = rng.random_range(i..candidates.len());
            candidates.swap(i, j);
        }
        let mut chosen = candidates[..k].to_vec();
        chosen.sort_unstable();
        let (lo, hi) = c.offset_m;
        for &i in &chosen {
            let offset = if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            };
            let n = robot_from_ct.rotation * self.bone.normal(&surface_ct_m[i]);
            points_robot_m[i] += n * offset;
        }
        chosen
    }

    /// Puts the articular, non-outlier points on the cartilage layer (see
    /// [`cartilage::CartilageLayer`]) and returns the indices of those left off the bone.
    /// Its own random streams (5, 6 and the thickness field's 7, 8).
    #[allow(clippy::too_many_arguments)]
    fn add_cartilage_layer(
        &self,
        robot_from_ct: &Isometry3<f64>,
        layer: &cartilage::CartilageLayer,
        seed: u64,
        is_outlier: &[bool],
        surface_ct_m: &[Point3<f64>],
        point_regions: &[u8],
        points_robot_m: &mut [Point3<f64>],
    ) -> Vec<usize> {
        let kind = self.bone.kind();
        let (stream, field_stream) = match kind {
            Bone::Femur => (5, 7),
            Bone::Tibia => (6, 8),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let field = crate::realism::field::SmoothField::new(
            layer.correlation_mm * 1e-3,
            seed,
            field_stream,
        );
        let t0 = layer.thickness_m(kind);
        let (lo, hi) = layer.pierced_share;
        let mut off = Vec::new();
        for i in 0..surface_ct_m.len() {
            let s = &surface_ct_m[i];
            if is_outlier[i] || !cartilage::is_articular(kind, s, point_regions[i]) {
                continue;
            }
            // Draw both numbers for every point, so the stream does not depend on the outcome.
            let pierced = rng.random::<f64>() < layer.pierce_probability;
            let u = if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            };
            let t = (t0 * (1.0 + layer.thickness_variation * field.at(s))).max(0.0);
            if pierced || t <= 0.0 {
                continue;
            }
            let n = robot_from_ct.rotation * self.bone.normal(s);
            points_robot_m[i] += n * (t * (1.0 - u));
            off.push(i);
        }
        off
    }

    /// Where a surgeon aiming at `target` touches the bone: displaced along the surface by an
    /// isotropic tangential Gaussian of RMS `error_m`, then onto the surface.
    fn pick(&self, rng: &mut ChaCha8Rng, target: &Point3<f64>, error_m: f64) -> Point3<f64> {
        let n = self.bone.normal(target);
        let t1 = n
            .cross(&if n.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            })
            .normalize();
        let t2 = n.cross(&t1);
        let s = error_m / std::f64::consts::SQRT_2;
        let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
        self.bone
            .project_to_surface(&(target + t1 * (a * s) + t2 * (b * s)))
    }
}

/// The simulator's bone as the laboratory's digitizer touches it under a [`Pattern`]: samples
/// drawn on the pattern's triangles of the 1 mm sampling mesh are projected onto the exact
/// surface, and the region and normal are the bone's.
struct PatternView<'a, B: BoneShape> {
    digitizer: &'a Digitizer<B>,
    triangle_regions: &'a [u8],
}

impl<B: BoneShape> Touchable for PatternView<'_, B> {
    fn vertices(&self) -> &[Point3<f64>] {
        &self.digitizer.mesh.vertices
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.digitizer.mesh.triangles
    }
    fn triangle_regions(&self) -> &[u8] {
        self.triangle_regions
    }
    fn onto_surface(&self, p: &Point3<f64>, _t: usize) -> (Point3<f64>, u8) {
        let q = self.digitizer.bone.project_to_surface(p);
        let r = self.digitizer.bone.region(&q);
        (q, r)
    }
    fn normal(&self, s: &Point3<f64>, _t: usize) -> Vector3<f64> {
        self.digitizer.bone.normal(s)
    }
    fn triangle_area(&self, t: usize) -> f64 {
        let mesh = &self.digitizer.mesh;
        mesh.triangle_area(&mesh.triangles[t])
    }
}

/// Where the bone lies on the table in front of the arm: the default placement of its plan
/// (`default_robot_from_ct_mm` in `data/plans/BONE.toml`, docs/plan.md), the one place that
/// pose is defined, so that digitized cases, the planner and the simulator agree.
pub fn plan_placement(plan: &std::path::Path) -> Result<Isometry3<f64>, BoneError> {
    controller::plan::Plan::load(plan)
        .map(|p| p.default_robot_from_ct)
        .map_err(|e| BoneError::Pose(e.to_string()))
}

/// Regions of `kind` as named in the digitizer's summary (`1,2 (distal/anterior, sides)`).
pub fn describe_regions(kind: Bone, regions: &[u8]) -> String {
    let names: Vec<&str> = regions.iter().map(|&r| kind.region_name(r)).collect();
    let codes: Vec<String> = regions.iter().map(u8::to_string).collect();
    format!("{} ({})", codes.join(","), names.join("; "))
}
