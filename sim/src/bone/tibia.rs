//! The synthetic proximal tibia: medial (concave, larger) and lateral (flatter) plateaus with a
//! 7° posterior slope, the intercondylar eminence with its two tubercles, the tibial tuberosity,
//! Gerdy's tubercle, and the metaphysis narrowing into a triangular shaft, as a smooth union of
//! exact primitives (see [`super::sdf`]).
//!
//! The design is a right tibia in millimetres (+x lateral, +y anterior, +z proximal), the
//! plateau centre at z = 0 and the shaft going down −z; it is scaled uniformly to the requested
//! plateau width and cut flat at the requested length.

use nalgebra::{Point3, Vector2, Vector3};

use super::femur::design_normal;
use super::sdf::{Capsule, Frame, Profile2, RoundCone, Sphere, smax, smin, smin_lazy, ssub_lazy};
use super::{Bone, BoneShape, Design, END_MARGIN_M, Landmark, Side, project_design, region};

/// Plateau width of the nominal design, millimetres (measured by the tests).
const NOMINAL_WIDTH_MM: f64 = 74.0;

/// Size and side of a tibia model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TibiaParams {
    /// Mediolateral width of the plateau (scales the whole bone uniformly), metres.
    pub plateau_width_m: f64,
    /// Length of the proximal tibia the model (the CT scan) covers, metres.
    pub length_m: f64,
    /// Which knee.
    pub side: Side,
}

impl Default for TibiaParams {
    fn default() -> Self {
        Self {
            plateau_width_m: 0.075,
            length_m: 0.080,
            side: Side::Right,
        }
    }
}

/// The design-frame primitives (millimetres of the nominal bone).
#[derive(Debug, Clone, Copy)]
struct Parts {
    /// The plateau's frame: tilted 7° so the posterior edge is lower.
    slope: Frame,
    medial_lobe: Profile2,
    lateral_lobe: Profile2,
    central_lobe: Profile2,
    medial_dish: Capsule,
    lateral_dish: Capsule,
    eminence: Capsule,
    medial_tubercle: Capsule,
    lateral_tubercle: Capsule,
    anterior_crest: RoundCone,
    posteromedial: RoundCone,
    posterolateral: RoundCone,
    tuberosity: Capsule,
    gerdy: Sphere,
    bottom: f64,
}

// Blend radii, millimetres.
const K_LOBES: f64 = 6.0;
const K_DISH: f64 = 3.0;
const K_EMINENCE: f64 = 7.0;
const K_SPINES: f64 = 3.0;
const K_SHAFT: f64 = 6.0;
const K_METAPHYSIS: f64 = 10.0;
const K_TUBEROSITY: f64 = 6.0;
const K_GERDY: f64 = 8.0;
const K_CAP: f64 = 2.0;
/// The tibial head: the plateau outline, its walls straight for `RIM_DEPTH` below the plateau
/// and then narrowing by `TAPER` mm per mm of depth into the metaphysis (a smooth ramp of
/// radius `K_RIM`), its rim rounded by `K_TOP`.
const RIM_DEPTH: f64 = 5.0;
const TAPER: f64 = 0.3;
const K_RIM: f64 = 4.0;
const K_TOP: f64 = 4.0;
/// The head ends (smoothly, inside the metaphysis) this far below the plateau.
const HEAD_DEPTH: f64 = 40.0;
const K_HEAD_END: f64 = 10.0;

impl Parts {
    fn new(bottom: f64) -> Self {
        let v = Vector3::new;
        let v2 = Vector2::new;
        Self {
            slope: Frame::about_x(v(0.0, 0.0, 0.0), 7f64.to_radians()),
            medial_lobe: Profile2::new(v2(-19.5, -7.0), v2(-19.5, 6.0), 19.0, 19.0),
            lateral_lobe: Profile2::new(v2(18.5, -6.0), v2(18.5, 5.0), 18.0, 18.0),
            central_lobe: Profile2::new(v2(-8.0, 2.0), v2(8.0, 2.0), 20.0, 20.0),
            medial_dish: Capsule::new(v(-20.5, -8.0, 50.0), v(-20.5, 6.0, 50.0), 52.5),
            lateral_dish: Capsule::new(v(19.0, -5.0, 60.0), v(19.0, 4.0, 60.0), 61.0),
            eminence: Capsule::new(v(0.5, -10.0, -4.0), v(0.5, 8.0, -4.0), 5.0),
            medial_tubercle: Capsule::new(v(-4.5, -1.0, -3.0), v(-4.5, -1.0, 3.5), 3.5),
            lateral_tubercle: Capsule::new(v(4.5, -2.5, -3.0), v(4.5, -2.5, 2.5), 3.5),
            anterior_crest: RoundCone::new(v(3.0, 4.0, -30.0), v(2.0, 5.0, -95.0), 15.0, 8.0),
            posteromedial: RoundCone::new(v(-13.0, -6.0, -30.0), v(-5.0, -4.0, -95.0), 16.0, 9.0),
            posterolateral: RoundCone::new(v(12.0, -7.0, -30.0), v(5.0, -4.0, -95.0), 15.0, 9.0),
            tuberosity: Capsule::new(v(5.0, 14.0, -20.0), v(4.0, 13.0, -42.0), 8.0),
            gerdy: Sphere::new(v(25.5, 12.5, -15.0), 8.0),
            bottom,
        }
    }

    /// The field. Parts far from the point are skipped where a cheap lower bound shows they
    /// cannot change the blend, so the value is bit-identical to [`Parts::dist_eager`].
    #[inline]
    fn dist(&self, q: &Vector3<f64>) -> f64 {
        let s = self.slope.to_local(q);
        // The head ends HEAD_DEPTH below the plateau (its end is a term of a smooth maximum,
        // hence a lower bound), the eminence lowers it by at most K_EMINENCE / 4; the shaft's
        // cones lie below z = -14 and two blends lower them by at most K_SHAFT / 2.
        let head_lb = -s.z - HEAD_DEPTH - K_EMINENCE / 4.0;
        let shaft_lb = q.z - SHAFT_Z_MAX - K_SHAFT / 2.0;
        let mut d = if head_lb < shaft_lb {
            let h = self.head(&s);
            smin_lazy(h, shaft_lb, K_METAPHYSIS, || self.shaft(q))
        } else {
            let b = self.shaft(q);
            smin_lazy(b, head_lb, K_METAPHYSIS, || self.head(&s))
        };
        // The tuberosity capsule lies in the box -4 <= x <= 13, 5 <= y <= 22, -50 <= z <= -12.
        let lb = (q.x - 4.5)
            .abs()
            .max((q.y - 13.5).abs())
            .max((q.z + 31.0).abs() - 10.5)
            - 8.5;
        d = smin_lazy(d, lb, K_TUBEROSITY, || self.tuberosity.dist(q));
        d = smin_lazy(d, self.gerdy.lower_bound(q), K_GERDY, || self.gerdy.dist(q));
        smax(d, self.bottom - q.z, K_CAP)
    }

    /// The head in the sloped plateau frame: outline walls, plateau, dishes, eminence.
    #[inline]
    fn head(&self, s: &Vector3<f64>) -> f64 {
        let mut head = self.head_core(s);
        // The dish capsules lie above z = -2.5 (medial) and z = -1 (lateral).
        head = ssub_lazy(head, -2.5 - s.z, K_DISH, || self.medial_dish.dist(s));
        head = ssub_lazy(head, -1.0 - s.z, K_DISH, || self.lateral_dish.dist(s));
        // The eminence and spines lie in |x| <= 8, -15 <= y <= 13, -9 <= z <= 7.
        let lb = (s.x.abs() - 8.0)
            .max((s.y + 1.0).abs() - 14.0)
            .max((s.z + 1.0).abs() - 8.0)
            - (K_SPINES + K_EMINENCE) / 4.0;
        smin_lazy(head, lb, K_EMINENCE, || self.eminence_group(s))
    }

    /// The plateau outline in the sloped frame: the medial lobe lies in x <= -0.5, the lateral
    /// in x >= 0.5, the central one in |x| <= 28, -18 <= y <= 22.
    #[inline]
    fn outline(&self, xy: &Vector2<f64>) -> f64 {
        let lobes = if xy.x < 0.0 {
            let m = self.medial_lobe.dist(xy);
            smin_lazy(m, 0.5 - xy.x, K_LOBES, || self.lateral_lobe.dist(xy))
        } else {
            let l = self.lateral_lobe.dist(xy);
            smin_lazy(l, xy.x + 0.5, K_LOBES, || self.medial_lobe.dist(xy))
        };
        let lb = (xy.x.abs() - 28.0).max((xy.y - 2.0).abs() - 20.0);
        smin_lazy(lobes, lb, K_LOBES, || self.central_lobe.dist(xy))
    }

    #[inline]
    fn head_core(&self, s: &Vector3<f64>) -> f64 {
        self.head_walls(s, self.outline(&Vector2::new(s.x, s.y)))
    }

    #[inline]
    fn head_walls(&self, s: &Vector3<f64>, outline: f64) -> f64 {
        // Walls: the outline shrunk with depth. The field's gradient is (∇outline, TAPER·ramp')
        // with norm at most √(1 + TAPER²): dividing by that keeps it 1-Lipschitz.
        let depth = -s.z - RIM_DEPTH;
        let ramp = 0.5 * (depth + (depth * depth + K_RIM * K_RIM).sqrt());
        let walls = (outline + TAPER * ramp) / (1.0 + TAPER * TAPER).sqrt();
        smax(smax(walls, s.z, K_TOP), -s.z - HEAD_DEPTH, K_HEAD_END)
    }

    #[inline]
    fn eminence_group(&self, s: &Vector3<f64>) -> f64 {
        let spines = smin(
            self.medial_tubercle.dist(s),
            self.lateral_tubercle.dist(s),
            K_SPINES,
        );
        smin(self.eminence.dist(s), spines, K_EMINENCE)
    }

    /// The shaft: the posteromedial cone lies in x <= 4, the posterolateral in x >= -4, the
    /// anterior crest in y >= -11.
    #[inline]
    fn shaft(&self, q: &Vector3<f64>) -> f64 {
        let back = if q.x < 0.0 {
            let m = self.posteromedial.dist(q);
            smin_lazy(m, -4.0 - q.x, K_SHAFT, || self.posterolateral.dist(q))
        } else {
            let l = self.posterolateral.dist(q);
            smin_lazy(l, q.x - 4.0, K_SHAFT, || self.posteromedial.dist(q))
        };
        smin_lazy(back, -11.0 - q.y, K_SHAFT, || self.anterior_crest.dist(q))
    }

    /// The same field evaluated without skipping anything (the reference for the tests).
    #[cfg(test)]
    fn dist_eager(&self, q: &Vector3<f64>) -> f64 {
        let s = self.slope.to_local(q);
        let xy = Vector2::new(s.x, s.y);
        let lobes = smin(
            self.medial_lobe.dist(&xy),
            self.lateral_lobe.dist(&xy),
            K_LOBES,
        );
        let outline = smin(lobes, self.central_lobe.dist(&xy), K_LOBES);
        let mut head = self.head_walls(&s, outline);
        head = smax(head, -self.medial_dish.dist(&s), K_DISH);
        head = smax(head, -self.lateral_dish.dist(&s), K_DISH);
        head = smin(head, self.eminence_group(&s), K_EMINENCE);
        let back = smin(
            self.posteromedial.dist(q),
            self.posterolateral.dist(q),
            K_SHAFT,
        );
        let shaft = smin(back, self.anterior_crest.dist(q), K_SHAFT);
        let mut d = smin(head, shaft, K_METAPHYSIS);
        d = smin(d, self.tuberosity.dist(q), K_TUBEROSITY);
        d = smin(d, self.gerdy.dist(q), K_GERDY);
        smax(d, self.bottom - q.z, K_CAP)
    }
}

/// The shaft's round cones lie below this height (design mm).
const SHAFT_Z_MAX: f64 = -14.0;

/// A synthetic proximal tibia (see the module docs).
#[derive(Debug, Clone)]
pub struct Tibia {
    params: TibiaParams,
    design: Design,
    parts: Parts,
    landmarks: [Landmark; 4],
    fiducials: [Point3<f64>; 5],
}

impl Tibia {
    /// The adult right tibia: plateau 75 mm wide, 80 mm of proximal tibia.
    pub fn adult() -> Self {
        Self::new(TibiaParams::default())
    }

    /// A tibia of the given size and side.
    pub fn new(params: TibiaParams) -> Self {
        let scale = params.plateau_width_m / (NOMINAL_WIDTH_MM * 1e-3);
        let design = Design::new(scale, params.side);
        let parts = Parts::new(-params.length_m / design.m_per_unit());
        let f = |q: &Vector3<f64>| parts.dist(q);
        let on_surface =
            |x: f64, y: f64, z: f64| design.to_ct(&project_design(&f, Vector3::new(x, y, z)));
        // The plateau's posterior rim corners are in area A (the tibia is subluxed forward);
        // with the tuberosity and the medial spine they span a tetrahedron far from flat.
        let landmarks = [
            Landmark {
                name: "tibial tuberosity",
                point_m: on_surface(4.5, 36.0, -24.0),
            },
            Landmark {
                name: "medial intercondylar tubercle",
                point_m: on_surface(-4.7, -0.5, 16.0),
            },
            Landmark {
                name: "posteromedial plateau rim",
                point_m: on_surface(-34.0, -28.0, 2.0),
            },
            Landmark {
                name: "posterolateral plateau rim",
                point_m: on_surface(32.0, -27.0, 2.0),
            },
        ];
        // Beads 1 mm under the accessible surface: both plateaus, the anteromedial face, near
        // the tuberosity, the lateral condyle.
        let bead = |x: f64, y: f64, z: f64| {
            let s = project_design(&f, Vector3::new(x, y, z));
            let n = design_normal(&f, &s);
            design.to_ct(&(s - n))
        };
        let fiducials = [
            bead(-20.0, 0.0, 10.0),
            bead(18.0, 0.0, 10.0),
            bead(-22.0, 32.0, -14.0),
            bead(12.0, 36.0, -32.0),
            bead(42.0, -2.0, -12.0),
        ];
        Self {
            params,
            design,
            parts,
            landmarks,
            fiducials,
        }
    }

    /// The parameters this tibia was made with.
    pub fn params(&self) -> &TibiaParams {
        &self.params
    }
}

/// Tibia area boundaries (design millimetres and degrees): the plateau is everything above
/// `TOP_Z`; below it, down to `LOW_Z`, the anterior sector (within `ANTERIOR_DEG` of +y) is
/// area A, the medial and lateral sectors out to `SIDE_DEG` are B and C; the rest is D.
const TOP_Z: f64 = -7.0;
const LOW_Z: f64 = -48.0;
const ANTERIOR_DEG: f64 = 48.0;
const SIDE_DEG: f64 = 126.0;

impl BoneShape for Tibia {
    fn kind(&self) -> Bone {
        Bone::Tibia
    }

    #[inline]
    fn sdf_m(&self, p: &Point3<f64>) -> f64 {
        self.parts.dist(&self.design.to_design(p)) * self.design.m_per_unit()
    }

    fn bounds_m(&self) -> (Point3<f64>, Point3<f64>) {
        self.design.bounds(
            Vector3::new(-40.0, -29.0, self.parts.bottom - 2.5),
            Vector3::new(39.0, 30.0, 11.0),
        )
    }

    fn region(&self, p: &Point3<f64>) -> u8 {
        if p.z < END_MARGIN_M - self.params.length_m {
            return region::NONE;
        }
        let q = self.design.to_design(p);
        if q.z > TOP_Z {
            return region::TIBIA_A;
        }
        if q.z < LOW_Z {
            return region::TIBIA_D;
        }
        // Angle from anterior, positive towards lateral.
        let phi = q.x.atan2(q.y).to_degrees();
        if phi.abs() <= ANTERIOR_DEG {
            region::TIBIA_A
        } else if (-SIDE_DEG..-ANTERIOR_DEG).contains(&phi) {
            region::TIBIA_B
        } else if phi > ANTERIOR_DEG && phi <= SIDE_DEG {
            region::TIBIA_C
        } else {
            region::TIBIA_D
        }
    }

    fn landmarks(&self) -> &[Landmark; 4] {
        &self.landmarks
    }

    fn fiducials_m(&self) -> &[Point3<f64>; 5] {
        &self.fiducials
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipping_far_parts_changes_no_bit() {
        let parts = Parts::new(-83.0);
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200_000 {
            let q = Vector3::new(
                -60.0 + 120.0 * next(),
                -60.0 + 120.0 * next(),
                -100.0 + 125.0 * next(),
            );
            assert_eq!(
                parts.dist(&q).to_bits(),
                parts.dist_eager(&q).to_bits(),
                "at {q:?}"
            );
        }
    }
}
