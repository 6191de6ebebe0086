//! Synthetic bones for tests, benchmarks and `tka-register experiment` (this crate may not
//! depend on `sim`); they are digitized by [`crate::digitizer`].
//!
//! A bone is a stack of closed contours on 1 mm CT slices (x mediolateral, y anteroposterior with
//! +y anterior, z proximodistal with +z proximal), each contour sampled every ~1 mm of arc, plus
//! extra contours on the rounded end (distal condyles, tibial plateau) where 1 mm slices would
//! leave gaps wider than ~1 mm on the surface. Neighbouring contours are stitched into an
//! outward-oriented triangle mesh, so data can be sampled on the surface itself rather than at
//! the model's points. Regions follow the simulator's convention ([`registration::io::Model::regions`]).
//!
//! Each cross-section is a star-shaped curve `r(θ, z) = R(θ, z)·s(z)`: an ellipse whose axes blend
//! from the shaft to the condyles or plateau, modulated by notches and bumps (intercondylar notch,
//! trochlear groove, posterior condyles, epicondyles; tibial tuberosity and PCL fossa), and
//! `s(z)` rounds the articular end off.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, UnitSphere};
use registration::io::Model;
use registration::wire::Bone;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// A generated bone: the mesh model with regions, and the reference points of the paper's
/// experiments.
#[derive(Debug, Clone)]
pub struct SyntheticBone {
    /// Which bone.
    pub bone: Bone,
    /// Vertices (metres, CT frame), outward mesh normals, triangles, per-vertex regions.
    pub model: Model,
    /// Region per triangle (from its centroid and normal).
    pub triangle_regions: Vec<u8>,
    /// Five "fiducials" 3 mm under the articular surface (the paper's tantalum markers): the
    /// position error is reported at their centroid.
    pub fiducials: Vec<Point3<f64>>,
    /// Four preregistration landmarks on the surface.
    pub landmarks: Vec<Point3<f64>>,
}

/// The cross-section radius model of one bone, in millimetres.
#[derive(Debug, Clone, Copy)]
struct Profile {
    bone: Bone,
    /// End of the rounding (z where `s` starts to drop below 1).
    z_round: f64,
    /// Rounding height: `s(z) = sqrt(1 − ((z − z_round)/h)²)`.
    h: f64,
    /// The other (open, shaft) end.
    z_open: f64,
}

fn smoothstep(a: f64, b: f64, x: f64) -> f64 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn bump(theta: f64, centre: f64, width: f64) -> f64 {
    // Angular distance, wrapped to (−π, π].
    let mut d = (theta - centre) % TAU;
    if d > PI {
        d -= TAU;
    }
    if d < -PI {
        d += TAU;
    }
    (-(d / width).powi(2)).exp()
}

impl Profile {
    fn of(bone: Bone) -> Profile {
        match bone {
            // Distal femur: apex (distal-most) at z = 0, shaft cut at z = 70 mm.
            Bone::Femur => Profile {
                bone,
                z_round: 28.0,
                h: 28.0,
                z_open: 70.0,
            },
            // Proximal tibia: shaft cut at z = −65 mm, plateau centre at z = 0.
            Bone::Tibia => Profile {
                bone,
                z_round: -7.0,
                h: 7.0,
                z_open: -65.0,
            },
        }
    }

    /// z of the rounded end's apex.
    fn z_apex(&self) -> f64 {
        match self.bone {
            Bone::Femur => self.z_round - self.h,
            Bone::Tibia => self.z_round + self.h,
        }
    }

    /// The rounding factor `s(z)`.
    fn s(&self, z: f64) -> f64 {
        let u = match self.bone {
            Bone::Femur => (self.z_round - z) / self.h,
            Bone::Tibia => (z - self.z_round) / self.h,
        };
        if u <= 0.0 {
            1.0
        } else {
            (1.0 - u * u).max(0.0).sqrt()
        }
    }

    /// Radius of the section at height `z` towards angle `theta` (0 = +x, π/2 = +y anterior).
    fn r(&self, theta: f64, z: f64) -> f64 {
        let (c, s) = (theta.cos(), theta.sin());
        match self.bone {
            Bone::Femur => {
                // 0 at the condyles, 1 at the shaft.
                let w = smoothstep(30.0, 62.0, z);
                let a = 38.0 + (15.0 - 38.0) * w;
                let b = 28.0 + (14.0 - 28.0) * w;
                // Squarer sections at the condyles (flat anterior flange and sides).
                let p = 3.0 + (2.0 - 3.0) * w;
                let base = ((c / a).abs().powf(p) + (s / b).abs().powf(p)).powf(-1.0 / p);
                let cond = 1.0 - w;
                let post = -FRAC_PI_2;
                let m = 1.0 - 0.20 * cond * bump(theta, post, 0.26) // intercondylar notch
                    + 0.07 * cond * (bump(theta, post - 0.8, 0.35) + bump(theta, post + 0.8, 0.35)) // posterior condyles
                    - 0.07 * cond * bump(theta, FRAC_PI_2, 0.30) // trochlear groove
                    + 0.05 * smoothstep(14.0, 24.0, z) * (1.0 - smoothstep(36.0, 46.0, z))
                        * (bump(theta, 0.0, 0.30) + bump(theta, PI, 0.30)); // epicondyles
                base * m * self.s(z)
            }
            Bone::Tibia => {
                // 0 at the plateau, 1 at the shaft.
                let w = 1.0 - smoothstep(-50.0, -15.0, z);
                let a = 39.0 + (14.0 - 39.0) * w;
                let b = 26.0 + (13.0 - 26.0) * w;
                let base = 1.0 / ((c / a).powi(2) + (s / b).powi(2)).sqrt();
                let plat = 1.0 - w;
                let m = 1.0 - 0.12 * plat * bump(theta, -FRAC_PI_2, 0.30) // PCL fossa
                    + 0.16 * bump(theta, FRAC_PI_2, 0.35)
                        * (-((z + 24.0) / 8.0).powi(2)).exp() // tuberosity
                    + 0.06 * w * bump(theta, FRAC_PI_2, 0.5); // anterior crest
                base * m * self.s(z)
            }
        }
    }

    fn point(&self, theta: f64, z: f64) -> Point3<f64> {
        let r = self.r(theta, z);
        Point3::new(r * theta.cos(), r * theta.sin(), z)
    }
}

/// One contour: angles of its points (increasing from 0) and the points (mm).
struct Row {
    thetas: Vec<f64>,
    points: Vec<Point3<f64>>,
}

fn contour(profile: &Profile, z: f64, spacing: f64) -> Row {
    const FINE: usize = 1440;
    let fine: Vec<Point3<f64>> = (0..=FINE)
        .map(|i| profile.point(TAU * i as f64 / FINE as f64, z))
        .collect();
    let mut arc = vec![0.0; FINE + 1];
    for i in 1..=FINE {
        arc[i] = arc[i - 1] + (fine[i] - fine[i - 1]).norm();
    }
    let total = arc[FINE];
    let n = ((total / spacing).round() as usize).max(6);
    let mut thetas = Vec::with_capacity(n);
    let mut k = 0;
    for j in 0..n {
        let target = total * j as f64 / n as f64;
        while k < FINE - 1 && arc[k + 1] < target {
            k += 1;
        }
        let f = if arc[k + 1] > arc[k] {
            (target - arc[k]) / (arc[k + 1] - arc[k])
        } else {
            0.0
        };
        thetas.push(TAU * (k as f64 + f) / FINE as f64);
    }
    let points = thetas.iter().map(|&t| profile.point(t, z)).collect();
    Row { thetas, points }
}

/// Heights of the contours: every whole millimetre (the CT slices), plus extra contours on the
/// rounded end wherever consecutive slices are more than ~1.3 mm apart along the surface.
fn row_heights(profile: &Profile) -> Vec<f64> {
    let apex = profile.z_apex();
    let dir = if profile.z_open > apex { 1.0 } else { -1.0 };
    let mean_r = |z: f64| {
        (0..16)
            .map(|i| profile.r(TAU * i as f64 / 16.0, z))
            .sum::<f64>()
            / 16.0
    };
    let slices: Vec<f64> = (1..)
        .map(|k| apex + dir * k as f64)
        .take_while(|z| (z - profile.z_open) * dir <= 1e-9)
        .collect();
    let mut heights = Vec::new();
    let mut prev = apex;
    for &z in &slices {
        // Meridian arc length from prev to z, finely sampled.
        const SUB: usize = 64;
        let mut arcs = vec![0.0; SUB + 1];
        for i in 1..=SUB {
            let za = prev + (z - prev) * (i - 1) as f64 / SUB as f64;
            let zb = prev + (z - prev) * i as f64 / SUB as f64;
            arcs[i] = arcs[i - 1] + ((zb - za).powi(2) + (mean_r(zb) - mean_r(za)).powi(2)).sqrt();
        }
        let extra = (arcs[SUB] / 1.0).round() as usize;
        if arcs[SUB] > 1.3 && extra > 1 {
            for e in 1..extra {
                let target = arcs[SUB] * e as f64 / extra as f64;
                let i = arcs.iter().position(|&a| a >= target).unwrap_or(SUB).max(1);
                let f = (target - arcs[i - 1]) / (arcs[i] - arcs[i - 1]).max(1e-12);
                heights.push(prev + (z - prev) * ((i - 1) as f64 + f) / SUB as f64);
            }
        }
        heights.push(z);
        prev = z;
    }
    heights
}

/// Stitches two contours (`lower` nearer the apex) into triangles, outward-oriented.
fn stitch(lower: &Row, lo: u32, upper: &Row, up: u32, apex_below: bool, tris: &mut Vec<[u32; 3]>) {
    let (na, nb) = (lower.thetas.len(), upper.thetas.len());
    let ta = |i: usize| if i == na { TAU } else { lower.thetas[i] };
    let tb = |j: usize| if j == nb { TAU } else { upper.thetas[j] };
    let ia = |i: usize| lo + (i % na) as u32;
    let ib = |j: usize| up + (j % nb) as u32;
    let (mut i, mut j) = (0, 0);
    while i < na || j < nb {
        let advance_a = j == nb || (i < na && ta(i + 1) < tb(j + 1));
        let t = if advance_a {
            i += 1;
            [ia(i - 1), ia(i), ib(j)]
        } else {
            j += 1;
            [ia(i), ib(j), ib(j - 1)]
        };
        // Rows run with increasing θ; "lower" is towards the apex. For the femur the apex is
        // below (−z), for the tibia above: flip the winding there to keep normals outward.
        tris.push(if apex_below { t } else { [t[0], t[2], t[1]] });
    }
}

/// Builds the mesh of a bone.
fn build(profile: &Profile) -> Model {
    let heights = row_heights(profile);
    let mut points = vec![Point3::new(0.0, 0.0, profile.z_apex())];
    let mut rows = Vec::new();
    let mut starts = Vec::new();
    for &z in &heights {
        let row = contour(profile, z, 1.0);
        starts.push(points.len() as u32);
        points.extend(row.points.iter().copied());
        rows.push(row);
    }
    let apex_below = profile.bone == Bone::Femur;
    let mut tris = Vec::new();
    // Fan from the apex to the first contour.
    let n0 = rows[0].points.len() as u32;
    for i in 0..n0 {
        let (a, b) = (starts[0] + i, starts[0] + (i + 1) % n0);
        tris.push(if apex_below { [0, b, a] } else { [0, a, b] });
    }
    for k in 0..rows.len() - 1 {
        stitch(
            &rows[k],
            starts[k],
            &rows[k + 1],
            starts[k + 1],
            apex_below,
            &mut tris,
        );
    }
    // To metres.
    for p in &mut points {
        *p = Point3::from(p.coords / 1000.0);
    }
    let normals = vertex_normals(&points, &tris);
    Model {
        points,
        normals: Some(normals),
        triangles: Some(tris),
        regions: None,
    }
}

fn vertex_normals(points: &[Point3<f64>], tris: &[[u32; 3]]) -> Vec<Vector3<f64>> {
    let mut sums = vec![Vector3::zeros(); points.len()];
    for t in tris {
        let [a, b, c] = t.map(|i| points[i as usize]);
        let n = (b - a).cross(&(c - a));
        for &i in t {
            sums[i as usize] += n;
        }
    }
    sums.iter().map(|s| s.normalize()).collect()
}

/// Region of a surface point from its position (m) and outward normal.
fn classify(bone: Bone, p: &Point3<f64>, n: &Vector3<f64>) -> u8 {
    match bone {
        // 4: posterior compartment (facing back); 2: medial/lateral sides and epicondyles;
        // 1: distal and anterior; 0: the shaft above 45 mm (under the quadriceps).
        Bone::Femur => {
            if n.y < -0.45 {
                4
            } else if p.z > 0.045 {
                0 // shaft under the quadriceps: not digitized
            } else if n.x.abs() > 0.65 {
                2
            } else {
                1
            }
        }
        // A (1): plateau and the anterior face down to the tuberosity; B (2) medial (+x) and
        // C (3) lateral (−x) sides; D (4): posterior and the distal shaft.
        Bone::Tibia => {
            let z_mm = p.z * 1000.0;
            if n.z > 0.35 || (n.y > 0.75 && z_mm > -36.0) {
                1
            } else if z_mm < -45.0 || n.y < -0.5 {
                4
            } else if n.x > 0.0 {
                2
            } else {
                3
            }
        }
    }
}

/// The point on the surface `depth_mm` under the surface at angle `theta`, height `z_mm`.
fn under_surface(profile: &Profile, theta: f64, z_mm: f64, depth_mm: f64) -> Point3<f64> {
    let p = profile.point(theta, z_mm);
    let inward = Vector3::new(-theta.cos(), -theta.sin(), 0.0);
    Point3::from((p.coords + inward * depth_mm) / 1000.0)
}

/// The synthetic distal femur (~75 mm wide, ~10⁴ points).
pub fn femur() -> SyntheticBone {
    make(Bone::Femur)
}

/// The synthetic proximal tibia (~78 mm wide, ~10⁴ points).
pub fn tibia() -> SyntheticBone {
    make(Bone::Tibia)
}

/// The synthetic bone by name.
pub fn bone(bone: Bone) -> SyntheticBone {
    make(bone)
}

fn make(bone: Bone) -> SyntheticBone {
    let profile = Profile::of(bone);
    let mut model = build(&profile);
    let normals = model.normals.clone().unwrap_or_default();
    let regions: Vec<u8> = model
        .points
        .iter()
        .zip(&normals)
        .map(|(p, n)| classify(bone, p, n))
        .collect();
    let tris = model.triangles.clone().unwrap_or_default();
    let triangle_regions = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| model.points[i as usize]);
            let g = Point3::from((a.coords + b.coords + c.coords) / 3.0);
            let n = (b - a).cross(&(c - a)).normalize();
            classify(bone, &g, &n)
        })
        .collect();
    model.regions = Some(regions);
    let (fiducials, landmarks) = match bone {
        Bone::Femur => (
            vec![
                under_surface(&profile, -FRAC_PI_2 - 0.75, 8.0, 3.0),
                under_surface(&profile, -FRAC_PI_2 + 0.75, 8.0, 3.0),
                under_surface(&profile, FRAC_PI_2, 35.0, 3.0),
                under_surface(&profile, 0.0, 25.0, 3.0),
                under_surface(&profile, PI, 25.0, 3.0),
            ],
            vec![
                under_surface(&profile, 0.0, 27.0, 0.0),
                under_surface(&profile, PI, 27.0, 0.0),
                under_surface(&profile, FRAC_PI_2, 42.0, 0.0),
                under_surface(&profile, FRAC_PI_2 - 0.9, 6.0, 0.0),
            ],
        ),
        Bone::Tibia => (
            vec![
                under_surface(&profile, 0.3, -4.0, 3.0),
                under_surface(&profile, PI - 0.3, -4.0, 3.0),
                under_surface(&profile, FRAC_PI_2, -24.0, 3.0),
                under_surface(&profile, -0.6, -15.0, 3.0),
                under_surface(&profile, PI + 0.6, -15.0, 3.0),
            ],
            vec![
                under_surface(&profile, FRAC_PI_2, -24.0, 0.0),
                under_surface(&profile, 0.1, -8.0, 0.0),
                under_surface(&profile, PI - 0.1, -8.0, 0.0),
                under_surface(&profile, FRAC_PI_2 + 0.2, -2.0, 0.0),
            ],
        ),
    };
    SyntheticBone {
        bone,
        model,
        triangle_regions,
        fiducials,
        landmarks,
    }
}

/// A rigid perturbation of exactly `angle` (rad) about a random axis through `centre`, followed
/// by a translation of exactly `distance` (m) in a random direction (the paper's "rototranslations
/// of random directions").
pub fn perturbation<R: Rng + ?Sized>(
    rng: &mut R,
    centre: &Point3<f64>,
    angle: f64,
    distance: f64,
) -> Isometry3<f64> {
    let axis: [f64; 3] = UnitSphere.sample(rng);
    let dir: [f64; 3] = UnitSphere.sample(rng);
    let rot = UnitQuaternion::from_scaled_axis(Vector3::from(axis) * angle);
    Translation3::from(Vector3::from(dir) * distance)
        * registration::geometry::rotation_about(centre, &rot)
}

/// Area share of each region label on the mesh.
pub fn region_shares(model: &Model, triangle_regions: &[u8]) -> Vec<(u8, f64)> {
    let tris = model.triangles.as_deref().unwrap_or(&[]);
    let mut sums = [0.0f64; 256];
    let mut total = 0.0;
    for (t, &r) in tris.iter().zip(triangle_regions) {
        let [a, b, c] = t.map(|i| model.points[i as usize]);
        let area = 0.5 * (b - a).cross(&(c - a)).norm();
        sums[r as usize] += area;
        total += area;
    }
    (0..=255u8)
        .filter(|&r| sums[r as usize] > 0.0)
        .map(|r| (r, sums[r as usize] / total))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bones_have_the_papers_size_and_closed_outward_meshes() {
        for b in [femur(), tibia()] {
            let m = &b.model;
            assert!(
                (8_000..16_000).contains(&m.points.len()),
                "{:?}: {} points",
                b.bone,
                m.points.len()
            );
            let width = registration::io::extent(&m.points) * 1000.0;
            assert!((60.0..100.0).contains(&width), "{width}");
            // Outward: normals point away from the axis on the sides.
            let tris = m.triangles.as_ref().unwrap();
            let mut outward = 0;
            for t in tris {
                let [a, bb, c] = t.map(|i| m.points[i as usize]);
                let n = (bb - a).cross(&(c - a));
                let g = (a.coords + bb.coords + c.coords) / 3.0;
                if n.x * g.x + n.y * g.y >= 0.0 {
                    outward += 1;
                }
            }
            assert!(outward as f64 > 0.97 * tris.len() as f64, "{:?}", b.bone);
            // Every vertex on some triangle (no orphans).
            let mut used = vec![false; m.points.len()];
            for t in tris {
                for &i in t {
                    used[i as usize] = true;
                }
            }
            assert!(used.iter().all(|&u| u));
        }
    }

    #[test]
    fn regions_cover_the_conventions() {
        let t = tibia();
        let shares = region_shares(&t.model, &t.triangle_regions);
        let get = |r| shares.iter().find(|s| s.0 == r).map_or(0.0, |s| s.1);
        // The paper: A ~39%, B and C ~12% each, D ~37%.
        assert!((get(1) - 0.39).abs() < 0.06, "{shares:?}");
        assert!((get(2) - 0.12).abs() < 0.05, "{shares:?}");
        assert!((get(3) - 0.12).abs() < 0.05, "{shares:?}");
        assert!((get(4) - 0.37).abs() < 0.06, "{shares:?}");
        let f = femur();
        let shares = region_shares(&f.model, &f.triangle_regions);
        assert!(shares.iter().map(|s| s.0).eq([0u8, 1, 2, 4]), "{shares:?}");
    }

    #[test]
    #[ignore]
    fn print_stats() {
        for b in [femur(), tibia()] {
            let m = &b.model;
            println!(
                "{:?}: {} points, {} triangles, extent {:.1} mm",
                b.bone,
                m.points.len(),
                m.triangles.as_ref().unwrap().len(),
                registration::io::extent(&m.points) * 1000.0
            );
            println!("  shares {:?}", region_shares(m, &b.triangle_regions));
            let s = registration::surface::Surface::new(m).unwrap();
            println!("  spacing {:.3} mm", s.spacing() * 1000.0);
            let path = std::env::temp_dir().join(format!("synthetic_{}.ply", b.bone.name()));
            registration::io::write_ply(
                &path,
                m,
                registration::io::PlyEncoding::BinaryLittleEndian,
            )
            .unwrap();
            let back = registration::io::read_model(&path).unwrap();
            assert_eq!(back.points.len(), m.points.len());
        }
    }
}
