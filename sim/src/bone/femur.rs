//! The synthetic distal femur: medial and lateral condyles, intercondylar notch, trochlear
//! groove, epicondyles, adductor tubercle and the metaphysis narrowing into the shaft, as a
//! smooth union of exact primitives (see [`super::sdf`]).
//!
//! The design is a right femur in millimetres (+x lateral, +y anterior, +z proximal), the most
//! distal point of the medial condyle at z = 0 and the joint centre near x = y = 0. It is scaled
//! uniformly to the requested epicondylar width and cut flat at the requested length, where the
//! CT scan of the distal femur would stop.

use nalgebra::{Point3, Vector2, Vector3};

#[cfg(test)]
use super::sdf::smin;
use super::sdf::{
    Capsule, Frame, Profile2, RoundCone, Sphere, extrude_rounded, min_lazy, smax, smin_lazy,
};
use super::{Bone, BoneShape, Design, END_MARGIN_M, Landmark, Side, project_design, region};

/// Epicondylar width of the nominal design, millimetres (measured by the tests).
const NOMINAL_WIDTH_MM: f64 = 78.5;

/// Size and side of a femur model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FemurParams {
    /// Transepicondylar width (scales the whole bone uniformly), metres.
    pub epicondylar_width_m: f64,
    /// Length of the distal femur the model (the CT scan) covers, metres.
    pub length_m: f64,
    /// Which knee.
    pub side: Side,
}

impl Default for FemurParams {
    fn default() -> Self {
        Self {
            epicondylar_width_m: 0.075,
            length_m: 0.080,
            side: Side::Right,
        }
    }
}

/// One condyle: a sagittal profile (hull of a posterior and an anterior circle) extruded
/// mediolaterally with rounded edges, in a frame turned about z.
#[derive(Debug, Clone, Copy)]
struct Condyle {
    frame: Frame,
    profile: Profile2,
    half_width: f64,
    round: f64,
}

impl Condyle {
    #[inline]
    fn dist(&self, q: &Vector3<f64>) -> f64 {
        let l = self.frame.to_local(q);
        let d2 = self.profile.dist(&Vector2::new(l.y, l.z));
        extrude_rounded(d2, l.x, 0.0, self.half_width, self.round)
    }
}

/// The design-frame primitives (millimetres of the nominal bone).
#[derive(Debug, Clone, Copy)]
struct Parts {
    medial_condyle: Condyle,
    lateral_condyle: Condyle,
    trochlea: Capsule,
    medial_column: RoundCone,
    lateral_column: RoundCone,
    medial_epicondyle: Sphere,
    lateral_epicondyle: Sphere,
    adductor_tubercle: Sphere,
    top: f64,
}

// Blend radii, millimetres.
const K_TROCHLEA: f64 = 7.0;
const K_COLUMNS: f64 = 8.0;
const K_METAPHYSIS: f64 = 12.0;
const K_EPICONDYLE: f64 = 10.0;
const K_TUBERCLE: f64 = 5.0;
const K_CAP: f64 = 2.0;
/// Above this height (design mm) the shaft is under the quadriceps: not accessible.
const PROXIMAL_LIMIT: f64 = 60.0;

impl Parts {
    fn new(top: f64) -> Self {
        let v = Vector3::new;
        let deg = f64::to_radians;
        Self {
            // Medial condyle: longer and more distal, turned so it diverges posteromedially.
            medial_condyle: Condyle {
                frame: Frame::about_z(v(-22.5, 0.0, 0.0), deg(-6.0)),
                profile: Profile2::new(
                    Vector2::new(-12.0, 21.0),
                    Vector2::new(6.0, 24.0),
                    21.0,
                    21.0,
                ),
                half_width: 13.5,
                round: 10.5,
            },
            // Lateral condyle: 2 mm less distal (the distal joint line is 2.5° off perpendicular to
            // the mechanical axis z), a larger anterior (trochlear) facet.
            lateral_condyle: Condyle {
                frame: Frame::about_z(v(21.5, 0.0, 0.0), deg(3.0)),
                profile: Profile2::new(
                    Vector2::new(-10.0, 21.5),
                    Vector2::new(7.0, 25.5),
                    19.5,
                    22.0,
                ),
                half_width: 13.0,
                round: 10.0,
            },
            // The trochlea bridges the condyles anteriorly; its front is the groove floor.
            trochlea: Capsule::new(v(-10.0, 10.0, 24.0), v(10.0, 10.0, 24.0), 14.0),
            // Metaphysis: two columns that narrow into the shaft (oval section, wider ML). The
            // shaft (anatomical axis) leans 6° laterally from the mechanical axis z.
            medial_column: RoundCone::new(v(-13.0, -2.0, 44.0), v(2.4, 3.5, 95.0), 19.0, 12.5),
            lateral_column: RoundCone::new(v(13.0, -2.0, 44.0), v(8.4, 3.5, 95.0), 18.0, 12.5),
            medial_epicondyle: Sphere::new(v(-28.0, -4.0, 28.0), 10.5),
            lateral_epicondyle: Sphere::new(v(27.5, -3.0, 25.0), 9.5),
            adductor_tubercle: Sphere::new(v(-29.0, -8.0, 42.0), 4.5),
            top,
        }
    }

    /// The field. Parts far from the point are skipped where a cheap lower bound shows they
    /// cannot change the blend, so the value is bit-identical to [`Parts::dist_eager`].
    #[inline]
    fn dist(&self, q: &Vector3<f64>) -> f64 {
        let distal_lb = q.z - DISTAL_Z_MAX - K_TROCHLEA / 4.0;
        let columns_lb = COLUMNS_Z_MIN - q.z - K_COLUMNS / 4.0;
        let mut d = if distal_lb < columns_lb {
            let a = self.distal(q);
            smin_lazy(a, columns_lb, K_METAPHYSIS, || self.columns(q))
        } else {
            let b = self.columns(q);
            smin_lazy(b, distal_lb, K_METAPHYSIS, || self.distal(q))
        };
        for (s, k) in [
            (&self.medial_epicondyle, K_EPICONDYLE),
            (&self.lateral_epicondyle, K_EPICONDYLE),
            (&self.adductor_tubercle, K_TUBERCLE),
        ] {
            d = smin_lazy(d, s.lower_bound(q), k, || s.dist(q));
        }
        smax(d, q.z - self.top, K_CAP)
    }

    /// Condyles and trochlea.
    #[inline]
    fn distal(&self, q: &Vector3<f64>) -> f64 {
        let condyles = if q.x < 0.0 {
            let m = self.medial_condyle.dist(q);
            min_lazy(m, LATERAL_CONDYLE_X_MIN - q.x, || {
                self.lateral_condyle.dist(q)
            })
        } else {
            let l = self.lateral_condyle.dist(q);
            min_lazy(l, q.x - MEDIAL_CONDYLE_X_MAX, || {
                self.medial_condyle.dist(q)
            })
        };
        // The trochlea capsule lies in the box |x| <= 24, -4 <= y <= 24, 10 <= z <= 38.
        let lb = (q.x.abs() - 24.0)
            .max((q.y - 10.0).abs() - 14.0)
            .max((q.z - 24.0).abs() - 14.0);
        smin_lazy(condyles, lb, K_TROCHLEA, || self.trochlea.dist(q))
    }

    /// The metaphysis.
    #[inline]
    fn columns(&self, q: &Vector3<f64>) -> f64 {
        if q.x < 0.0 {
            let m = self.medial_column.dist(q);
            smin_lazy(m, LATERAL_COLUMN_X_MIN - q.x, K_COLUMNS, || {
                self.lateral_column.dist(q)
            })
        } else {
            let l = self.lateral_column.dist(q);
            smin_lazy(l, q.x - MEDIAL_COLUMN_X_MAX, K_COLUMNS, || {
                self.medial_column.dist(q)
            })
        }
    }

    /// The same field evaluated without skipping anything (the reference for the tests).
    #[cfg(test)]
    fn dist_eager(&self, q: &Vector3<f64>) -> f64 {
        let condyles = self
            .medial_condyle
            .dist(q)
            .min(self.lateral_condyle.dist(q));
        let distal = smin(condyles, self.trochlea.dist(q), K_TROCHLEA);
        let columns = smin(
            self.medial_column.dist(q),
            self.lateral_column.dist(q),
            K_COLUMNS,
        );
        let mut d = smin(distal, columns, K_METAPHYSIS);
        d = smin(d, self.medial_epicondyle.dist(q), K_EPICONDYLE);
        d = smin(d, self.lateral_epicondyle.dist(q), K_EPICONDYLE);
        d = smin(d, self.adductor_tubercle.dist(q), K_TUBERCLE);
        smax(d, q.z - self.top, K_CAP)
    }
}

// Extents of the parts (design mm, rounded outward) for the lower bounds that let the field
// skip far parts: the medial condyle lies in x <= -6.25, the lateral in x >= 7.0; condyles and
// trochlea below z = 47.5; the metaphysis columns above z = 25, the medial one in x <= 14.9 and
// the lateral in x >= -5.
const MEDIAL_CONDYLE_X_MAX: f64 = -6.0;
const LATERAL_CONDYLE_X_MIN: f64 = 6.5;
const DISTAL_Z_MAX: f64 = 48.0;
const COLUMNS_Z_MIN: f64 = 25.0;
const MEDIAL_COLUMN_X_MAX: f64 = 15.5;
const LATERAL_COLUMN_X_MIN: f64 = -5.5;

/// A synthetic distal femur (see the module docs).
#[derive(Debug, Clone)]
pub struct Femur {
    params: FemurParams,
    design: Design,
    parts: Parts,
    landmarks: [Landmark; 4],
    fiducials: [Point3<f64>; 5],
}

impl Femur {
    /// The adult right femur: 75 mm across the epicondyles, 80 mm of distal femur.
    pub fn adult() -> Self {
        Self::new(FemurParams::default())
    }

    /// A femur of the given size and side.
    pub fn new(params: FemurParams) -> Self {
        let scale = params.epicondylar_width_m / (NOMINAL_WIDTH_MM * 1e-3);
        let design = Design::new(scale, params.side);
        let parts = Parts::new(params.length_m / design.m_per_unit());
        let f = |q: &Vector3<f64>| parts.dist(q);
        let on_surface =
            |x: f64, y: f64, z: f64| design.to_ct(&project_design(&f, Vector3::new(x, y, z)));
        let landmarks = [
            Landmark {
                name: "medial epicondyle",
                point_m: on_surface(-42.0, -4.0, 27.0),
            },
            Landmark {
                name: "lateral epicondyle",
                point_m: on_surface(41.0, -3.0, 24.0),
            },
            Landmark {
                name: "trochlear groove",
                point_m: on_surface(0.0, 32.0, 24.0),
            },
            Landmark {
                name: "anterior femoral cortex",
                point_m: on_surface(0.0, 30.0, 58.0),
            },
        ];
        // Beads 1 mm under the accessible surface: distal medial and lateral condyles, lateral
        // trochlear facet, medial epicondylar ridge, anterior cortex.
        let bead = |x: f64, y: f64, z: f64| {
            let s = project_design(&f, Vector3::new(x, y, z));
            let n = design_normal(&f, &s);
            design.to_ct(&(s - n))
        };
        let fiducials = [
            bead(-22.0, -4.0, -6.0),
            bead(21.0, -2.0, -6.0),
            bead(20.0, 40.0, 28.0),
            bead(-45.0, 4.0, 36.0),
            bead(-8.0, 30.0, 50.0),
        ];
        Self {
            params,
            design,
            parts,
            landmarks,
            fiducials,
        }
    }

    /// The parameters this femur was made with.
    pub fn params(&self) -> &FemurParams {
        &self.params
    }
}

/// Outward unit normal of a design-frame field.
pub(crate) fn design_normal(f: &dyn Fn(&Vector3<f64>) -> f64, q: &Vector3<f64>) -> Vector3<f64> {
    const H: f64 = 1e-5;
    let g = Vector3::new(
        f(&(q + Vector3::x() * H)) - f(&(q - Vector3::x() * H)),
        f(&(q + Vector3::y() * H)) - f(&(q - Vector3::y() * H)),
        f(&(q + Vector3::z() * H)) - f(&(q - Vector3::z() * H)),
    );
    g / g.norm().max(1e-300)
}

impl BoneShape for Femur {
    fn kind(&self) -> Bone {
        Bone::Femur
    }

    #[inline]
    fn sdf_m(&self, p: &Point3<f64>) -> f64 {
        self.parts.dist(&self.design.to_design(p)) * self.design.m_per_unit()
    }

    fn bounds_m(&self) -> (Point3<f64>, Point3<f64>) {
        self.design.bounds(
            Vector3::new(-42.0, -37.0, -2.5),
            Vector3::new(41.0, 33.0, self.parts.top + 2.5),
        )
    }

    fn region(&self, p: &Point3<f64>) -> u8 {
        if p.z > self.params.length_m - END_MARGIN_M {
            return region::NONE;
        }
        let q = self.design.to_design(p);
        // Not exposed by the arthrotomy: the shaft under the quadriceps, and behind a boundary
        // that runs 12 mm behind the joint centre up the posterior condyles and rises to 4 mm
        // behind it on the metaphysis: the posterior condyles and the popliteal surface. The
        // distal-most 6 mm of the condyles stay accessible (the knee is flexed).
        let behind = -12.0 + 8.0 * ((q.z - 40.0) / 15.0).clamp(0.0, 1.0);
        if q.z > PROXIMAL_LIMIT || (q.y < behind && q.z > 6.0) {
            return region::FEMUR_POSTERIOR;
        }
        let n = self.normal(p);
        if q.x.abs() > 27.0 && n.x.abs() > 0.6 {
            return region::FEMUR_SIDES;
        }
        region::FEMUR_DISTAL_ANTERIOR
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
        let parts = Parts::new(83.0);
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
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
                -20.0 + 130.0 * next(),
            );
            assert_eq!(
                parts.dist(&q).to_bits(),
                parts.dist_eager(&q).to_bits(),
                "at {q:?}"
            );
        }
    }
}
