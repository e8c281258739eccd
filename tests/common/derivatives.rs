//! Random small beds and the finite-difference check of an energy's
//! gradient and Hessian, shared by the contact and bonded tests.
#![allow(dead_code)]
use granpack::bed::{Bed, Disk, Material, Metrics, Model, Provenance, SCHEMA, Support};
use granpack::container::{Container, Wall};
use granpack::equilibrium::energy::Energy;
use proptest::prelude::*;

/// 2-5 disks of radius 100-200 um crowded into 0.4 mm x 0.4 mm of a 1 mm
/// box, each bonded (supported) to its predecessor and to disk 0.
pub fn small_bed() -> impl Strategy<Value = (Bed, Vec<f64>)> {
    (2usize..6).prop_flat_map(|n| {
        (
            prop::collection::vec((2e-4..6e-4f64, 1.2e-4..5e-4f64, 1e-4..2e-4f64), n),
            prop::collection::vec(-2e-5..2e-5f64, 2 * n),
        )
            .prop_map(|(xyr, u)| {
                let disks = xyr
                    .iter()
                    .enumerate()
                    .map(|(k, &(x, y, r))| Disk {
                        x,
                        y,
                        r,
                        m: 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * 2650.0,
                        supports: if k == 0 {
                            [Support::Wall(Wall::Bottom), Support::Wall(Wall::Left)]
                        } else {
                            [Support::Disk(0), Support::Disk(k - 1)]
                        },
                        theta: None,
                    })
                    .collect();
                let bed = Bed {
                    schema: SCHEMA.into(),
                    provenance: Provenance::default(),
                    container: Container { width: 8e-4 },
                    material: Material::default(),
                    model: Model::None,
                    disks,
                    contacts: Vec::new(),
                    wall_contacts: Vec::new(),
                    metrics: Metrics::default(),
                };
                (bed, u)
            })
    })
}

/// Smallest |overlap| of any one-sided term: finite differences across a
/// kink of max(0, o)^2 are meaningless, so such cases are skipped.
fn kink_distance(e: &Energy, u: &[f64]) -> f64 {
    let n = e.n();
    let mut m = f64::INFINITY;
    for i in 0..n {
        for j in i + 1..n {
            m = m.min(e.pair_geometry(u, i, j).2.abs());
        }
        for w in Wall::ALL {
            m = m.min(e.wall_term(u, i, w).0.abs());
        }
    }
    m
}

/// Gradient and Hessian against central differences (energy differences
/// in difference form; gradient differences for the Hessian).
pub fn check(e: &Energy, u: &[f64]) -> Result<(), TestCaseError> {
    let n = u.len();
    let h = 1e-10;
    prop_assume!(kink_distance(e, u) > 1e3 * h);
    let mut g = vec![0.0; n];
    e.gradient(u, &mut g);
    let mut dense = vec![0.0; n * n];
    for (r, c, v) in e.hessian(u, true) {
        dense[r * n + c] += v;
        if r != c {
            dense[c * n + r] += v;
        }
    }
    let fscale = e.k * 1e-4;
    for k in 0..n {
        let mut du = vec![0.0; n];
        du[k] = h;
        let up = e.delta(u, &du);
        du[k] = -h;
        let down = e.delta(u, &du);
        let fd = (up - down) / (2.0 * h);
        prop_assert!(
            (fd - g[k]).abs() <= 1e-6 * (fscale + g[k].abs()),
            "dof {k}: fd {fd} vs {}",
            g[k]
        );
        let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
        let mut up_u = u.to_vec();
        up_u[k] += h;
        e.gradient(&up_u, &mut gp);
        let mut dn_u = u.to_vec();
        dn_u[k] -= h;
        e.gradient(&dn_u, &mut gm);
        for r in 0..n {
            let fd = (gp[r] - gm[r]) / (2.0 * h);
            let an = dense[r * n + k];
            prop_assert!((fd - an).abs() <= 1e-5 * e.k, "H[{r},{k}]: fd {fd} vs {an}");
        }
    }
    Ok(())
}
