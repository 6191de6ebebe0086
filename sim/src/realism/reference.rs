//! The truth known only through fiducials, as in the paper's trials (its section 5): the five
//! beads are located in the CT (σ per axis `ct_sigma_mm`) and touched with the digitizer (its
//! noise), and the reference `robot_from_ct` is the least-squares fit of the two
//! (Horn/Arun, `registration::geometry::fit_rigid`). The registration is then scored against
//! that reference, as the paper had to; the cuts are still measured on the true bone.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::ReferenceErrors;

/// The reference transform observed through `fiducials_ct` of a bone at `truth`
/// (`robot_from_ct`), with the digitizer's per-axis σ `digitizer_sigma_m`; seeded.
pub fn observed_reference(
    truth: &Isometry3<f64>,
    fiducials_ct: &[Point3<f64>],
    cfg: &ReferenceErrors,
    digitizer_sigma_m: f64,
    seed: u64,
    stream: u64,
) -> Isometry3<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    let mut g = |s: f64| -> Vector3<f64> {
        let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
        Vector3::new(n(), n(), n()) * s
    };
    let ct_sigma = cfg.ct_sigma_mm * 1e-3;
    let located: Vec<Point3<f64>> = fiducials_ct.iter().map(|f| f + g(ct_sigma)).collect();
    let touched: Vec<Point3<f64>> = fiducials_ct
        .iter()
        .map(|f| truth * f + g(digitizer_sigma_m))
        .collect();
    registration::geometry::fit_rigid(&located, &touched).unwrap_or(*truth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bone::{Anatomy, Bone, BoneShape};
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn five_fiducials_give_the_papers_reference_error() {
        let bone = Anatomy::adult(Bone::Femur);
        let f = bone.fiducials_m();
        let truth = Isometry3::from_parts(
            Translation3::new(0.5, -0.3, 0.4),
            UnitQuaternion::from_euler_angles(0.3, 0.1, -0.2),
        );
        let cfg = ReferenceErrors {
            enabled: true,
            ct_sigma_mm: 0.08,
        };
        let (mut deg, mut mm) = (Vec::new(), Vec::new());
        for seed in 0..200 {
            let r =
                observed_reference(&truth, f, &cfg, 0.3e-3 / crate::digitizer::CHI3_95, seed, 1);
            let e = truth.inverse() * r;
            deg.push(e.rotation.angle().to_degrees());
            let c = f.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 5.0;
            mm.push(((r * Point3::from(c)) - (truth * Point3::from(c))).norm() * 1e3);
        }
        deg.sort_by(f64::total_cmp);
        mm.sort_by(f64::total_cmp);
        // The paper: "within 0.5° and 0.25 mm" (95% of the draws here).
        assert!(deg[190] < 0.5 && deg[190] > 0.05, "{}", deg[190]);
        assert!(mm[190] < 0.25 && mm[190] > 0.05, "{}", mm[190]);
        let none = ReferenceErrors {
            ct_sigma_mm: 0.0,
            ..cfg
        };
        let exact = truth.inverse() * observed_reference(&truth, f, &none, 0.0, 1, 1);
        assert!(exact.translation.vector.norm() < 1e-12 && exact.rotation.angle() < 1e-9);
    }
}
