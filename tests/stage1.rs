//! Stage 1 (gravity advancing front): invariants over seeds, distributions,
//! orders and repose angles; closed-form degenerate beds; determinism.

use granpack::front::{Order, Packing};
use granpack::pipeline::{GenerateSettings, stage1, stage1_packing};
use granpack::sizes::DistKind;
use granpack::{Model, Support, Wall};
use proptest::prelude::*;

fn settings(n: usize, dist: DistKind, order: Order, repose: f64, seed: u64) -> GenerateSettings {
    let mut s = GenerateSettings {
        seed,
        ..Default::default()
    };
    s.packing.n = Some(n);
    s.sizes.dist = dist;
    s.packing.order = order;
    s.packing.repose_deg = repose;
    s.equilibrium.model = Model::None;
    s
}

const DISTS: [DistKind; 5] = [
    DistKind::Normal,
    DistKind::Uniform,
    DistKind::Exponential,
    DistKind::Bernoulli,
    DistKind::Lognormal,
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]
    #[test]
    fn invariants_hold_for_every_distribution_order_and_repose(
        seed in 0u64..1_000_000,
        dist in 0usize..5,
        sweep in any::<bool>(),
        repose_off in any::<bool>(),
    ) {
        let order = if sweep { Order::Sweep } else { Order::Lowest };
        let s = settings(400, DISTS[dist], order, if repose_off { 90.0 } else { 30.0 }, seed);
        let p = stage1_packing(&s).unwrap();
        prop_assert_eq!(p.xy.len(), 400, "every requested disk is placed");
        prop_assert_eq!(p.fallbacks, 0);
        if let Err(e) = p.check_invariants(s.packing.repose_deg) {
            return Err(TestCaseError::fail(e));
        }
    }
}

#[test]
fn packing_fraction_of_a_normal_bed_is_dense_and_random() {
    let bed = stage1(&settings(20_000, DistKind::Normal, Order::Lowest, 30.0, 3)).unwrap();
    let phi = bed.metrics.packing_fraction.unwrap();
    assert!((0.79..0.84).contains(&phi), "phi = {phi}");
    // Every disk has two supports: z close to 4 (walls count once).
    assert!(
        (3.8..4.2).contains(&bed.metrics.coordination_number),
        "z = {}",
        bed.metrics.coordination_number
    );
}

/// Least-squares slope of the column tops across the width, in degrees.
fn surface_tilt_deg(p: &Packing) -> f64 {
    let dmax = 2.0 * p.r.iter().copied().fold(0.0, f64::max);
    let cols = (p.width / dmax).floor() as usize;
    let cw = p.width / cols as f64;
    let mut top = vec![0.0f64; cols];
    for (xy, r) in p.xy.iter().zip(&p.r) {
        let c = ((xy[0] / cw) as usize).min(cols - 1);
        top[c] = top[c].max(xy[1] + r);
    }
    let xs: Vec<f64> = (0..cols).map(|c| (c as f64 + 0.5) * cw).collect();
    let (mx, my) = (
        xs.iter().sum::<f64>() / cols as f64,
        top.iter().sum::<f64>() / cols as f64,
    );
    let sxy: f64 = xs.iter().zip(&top).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    (sxy / sxx).atan().to_degrees()
}

#[test]
fn sweep_order_restarts_at_the_left_wall_and_builds_no_ramp() {
    for order in [Order::Sweep, Order::Lowest] {
        let p = stage1_packing(&settings(5_000, DistKind::Normal, order, 30.0, 11)).unwrap();
        let tilt = surface_tilt_deg(&p);
        assert!(tilt.abs() < 5.0, "{order:?}: surface tilted {tilt:.1} deg");
    }
}

#[test]
fn monodisperse_column_in_a_box_one_diameter_wide_stacks_exactly() {
    let r = 1e-3;
    let mut s = settings(6, DistKind::Uniform, Order::Lowest, 30.0, 1);
    s.sizes.dist = DistKind::Bernoulli;
    s.sizes.p = 1.0;
    s.sizes.rmin = Some(0.5 * r);
    s.sizes.rmax = Some(r);
    s.packing.width = Some(2.0 * r);
    let p = stage1_packing(&s).unwrap();
    for (k, xy) in p.xy.iter().enumerate() {
        assert!((xy[0] - r).abs() < 1e-15, "disk {k} off axis: {xy:?}");
        assert!(
            (xy[1] - (2 * k + 1) as f64 * r).abs() < 1e-12 * (k + 1) as f64,
            "disk {k} at {xy:?}"
        );
    }
    assert_eq!(
        p.supports[0],
        [Support::Wall(Wall::Left), Support::Wall(Wall::Bottom)]
    );
    p.check_invariants(30.0).unwrap();
}

#[test]
fn one_and_two_disks_rest_in_the_corners() {
    for n in [1, 2] {
        let p = stage1_packing(&settings(n, DistKind::Normal, Order::Lowest, 30.0, 5)).unwrap();
        assert_eq!(p.xy.len(), n);
        for (xy, r) in p.xy.iter().zip(&p.r) {
            assert!((xy[1] - r).abs() < 1e-15, "on the floor");
        }
        p.check_invariants(30.0).unwrap();
    }
}

#[test]
fn repose_zero_and_ninety_and_a_wide_radius_ratio_give_valid_beds() {
    for repose in [0.0, 90.0] {
        let p =
            stage1_packing(&settings(500, DistKind::Uniform, Order::Lowest, repose, 2)).unwrap();
        p.check_invariants(repose).unwrap();
    }
    let mut s = settings(1000, DistKind::Uniform, Order::Lowest, 30.0, 4);
    s.sizes.rmin = Some(10e-6);
    s.sizes.rmax = Some(1e-3);
    let p = stage1_packing(&s).unwrap();
    assert_eq!(p.xy.len(), 1000);
    p.check_invariants(30.0).unwrap();
}

#[test]
fn height_mode_fills_the_container_to_the_height() {
    let mut s = settings(1, DistKind::Normal, Order::Lowest, 30.0, 8);
    s.packing.n = None;
    s.packing.width = Some(5e-3);
    s.packing.height = Some(5e-3);
    let p = stage1_packing(&s).unwrap();
    assert!(p.xy.len() > 100);
    assert!(p.xy.iter().zip(&p.r).all(|(xy, r)| xy[1] + r <= 5e-3));
    p.check_invariants(30.0).unwrap();
}

#[test]
fn same_seed_gives_identical_beds_and_json_round_trips_bit_for_bit() {
    let s = settings(2000, DistKind::Lognormal, Order::Lowest, 30.0, 99);
    let (a, b) = (stage1(&s).unwrap(), stage1(&s).unwrap());
    assert_eq!(a, b);
    let mut buf = Vec::new();
    granpack::io::json::write(&a, &mut buf).unwrap();
    let back = granpack::io::json::read(&buf).unwrap();
    assert_eq!(back, a, "floats read back bit-identical");
    let other = stage1(&settings(
        2000,
        DistKind::Lognormal,
        Order::Lowest,
        30.0,
        100,
    ))
    .unwrap();
    assert_ne!(other.disks, a.disks, "another seed gives another packing");
}

#[test]
fn stage1_bed_passes_verify() {
    let bed = stage1(&settings(
        1000,
        DistKind::Exponential,
        Order::Sweep,
        30.0,
        6,
    ))
    .unwrap();
    let report = granpack::verify::verify(&bed, &Default::default());
    assert!(report.violations.is_empty(), "{}", report.summary());
}

#[test]
fn bernoulli_bed_with_many_stale_pockets_places_every_disk() {
    // Regression: stale queue entries used to count as tries, so a disk could
    // find "no position" with hundreds of live pockets queued (disk 1255 of 1e5).
    let p = stage1_packing(&settings(
        100_000,
        DistKind::Bernoulli,
        Order::Lowest,
        30.0,
        1,
    ))
    .unwrap();
    assert_eq!(p.xy.len(), 100_000);
    assert_eq!(p.fallbacks, 0);
}

#[test]
fn laminae_alternate_coarse_and_fine_layers_of_the_given_thickness() {
    let mut s = settings(3000, DistKind::Uniform, Order::Lowest, 30.0, 2);
    s.sizes.rmin = Some(200e-6);
    s.sizes.rmax = Some(400e-6);
    s.packing.width = Some(20e-3);
    s.packing.arrange = granpack::front::Arrange::Laminae;
    let mut fine = s.sizes.clone();
    fine.rmin = Some(40e-6);
    fine.rmax = Some(100e-6);
    s.packing.laminae = Some(granpack::front::Laminae {
        thickness: 2e-3,
        other: fine,
        other_thickness: 1e-3,
    });
    let p = stage1_packing(&s).unwrap();
    p.check_invariants(30.0).unwrap();
    // Mean radius in the middle of the first coarse layer and the first fine layer.
    let mean_r = |y0: f64, y1: f64| {
        let v: Vec<f64> =
            p.xy.iter()
                .zip(&p.r)
                .filter(|(xy, _)| (y0..y1).contains(&xy[1]))
                .map(|(_, r)| *r)
                .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (coarse, fine) = (mean_r(0.5e-3, 1.5e-3), mean_r(2.3e-3, 2.7e-3));
    assert!(
        coarse > 250e-6 && fine < 110e-6,
        "coarse layer mean r {coarse}, fine layer mean r {fine}"
    );
}

#[test]
fn graded_beds_fine_or_coarsen_upward() {
    for (arrange, upward_finer) in [
        (granpack::front::Arrange::GradedUp, true),
        (granpack::front::Arrange::GradedDown, false),
    ] {
        let mut s = settings(2000, DistKind::Uniform, Order::Lowest, 30.0, 3);
        s.packing.arrange = arrange;
        let p = stage1_packing(&s).unwrap();
        p.check_invariants(30.0).unwrap();
        let h = p.xy.iter().map(|q| q[1]).fold(0.0, f64::max);
        let mean = |lo: f64, hi: f64| {
            let v: Vec<f64> =
                p.xy.iter()
                    .zip(&p.r)
                    .filter(|(q, _)| q[1] >= lo * h && q[1] < hi * h)
                    .map(|(_, r)| *r)
                    .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        let (bottom, top) = (mean(0.0, 0.3), mean(0.7, 1.0));
        assert_eq!(
            top < bottom,
            upward_finer,
            "{arrange:?}: bottom {bottom}, top {top}"
        );
    }
}

#[test]
fn extreme_but_valid_beds_are_packed_with_the_invariants_holding() {
    let mono = |n: usize, width: Option<f64>, order: Order| {
        let mut s = settings(n, DistKind::Bernoulli, order, 30.0, 9);
        s.sizes.p = 1.0;
        s.packing.width = width;
        s
    };
    let mut cases = vec![
        (
            "monodisperse crystal, lowest",
            mono(2000, None, Order::Lowest),
        ),
        (
            "monodisperse crystal, sweep",
            mono(2000, None, Order::Sweep),
        ),
        // Exactly one diameter wide, and a hair wider: a single column.
        ("width = dmax", mono(50, Some(2.0 * 400e-6), Order::Lowest)),
        (
            "width = dmax (1 + 1e-12)",
            mono(50, Some(2.0 * 400e-6 * (1.0 + 1e-12)), Order::Sweep),
        ),
    ];
    for (dist, p) in [(DistKind::Bernoulli, 0.5), (DistKind::Uniform, 0.5)] {
        let mut s = settings(1500, dist, Order::Lowest, 30.0, 10);
        s.sizes.p = p;
        s.sizes.rmin = Some(1e-6);
        s.sizes.rmax = Some(1e-3);
        cases.push(("radius ratio 1000:1", s));
    }
    for (name, s) in cases {
        // Bounded: a case that does not finish within a minute fails (none may hang).
        let (tx, rx) = std::sync::mpsc::channel();
        let s2 = s.clone();
        std::thread::spawn(move || tx.send(stage1_packing(&s2)).unwrap());
        let p = rx
            .recv_timeout(std::time::Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("{name}: stage 1 did not finish within 60 s"))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(p.xy.len(), s.packing.n.unwrap(), "{name}");
        p.check_invariants(30.0)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let bed = stage1(&s).unwrap();
        let text = serde_json::to_string(&bed).unwrap();
        assert!(
            !text.contains("NaN") && !text.contains("inf"),
            "{name}: non-finite value in the bed file"
        );
        let report = granpack::verify::verify(&bed, &Default::default());
        assert!(report.violations.is_empty(), "{name}: {}", report.summary());
    }
}

/// The fuzz target's decoding of bytes into a stage-1 run (tests/fuzz/fuzz_targets/stage1.rs).
fn fuzz_stage1(data: &[u8]) {
    let repose = [30.0, 90.0, 0.0, 45.0][(data[0] % 4) as usize];
    let radii: Vec<f64> = data[4..]
        .chunks_exact(2)
        .take(600)
        .map(|c| 1e-5 * 1000f64.powf(u16::from_le_bytes([c[0], c[1]]) as f64 / 65535.0))
        .collect();
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let rmin = radii.iter().copied().fold(f64::INFINITY, f64::min);
    let width = 2.0 * rmax * (1.0 + 39.0 * data[2] as f64 / 255.0);
    let settings = granpack::front::PackingSettings {
        repose_deg: repose,
        order: if data[1] & 1 == 1 {
            Order::Sweep
        } else {
            Order::Lowest
        },
        ..Default::default()
    };
    let p = granpack::front::pack(
        width,
        rmax,
        granpack::front::Radii::List(&radii),
        &settings,
        0.5 * (rmin + rmax),
    )
    .unwrap();
    assert_eq!(p.xy.len(), radii.len());
    p.check_invariants(repose).unwrap();
}

#[test]
fn fuzz_crash_repose_zero_fallback_disks_are_flagged_not_checked_against_the_gravity_rules() {
    // Found by cargo fuzz (stage1): at repose 0 no pocket held disk 13, which went
    // to the fallback position; the checker treated it as an ordinary disk.
    let data = [
        58, 0, 0, 0, 25, 0, 0, 0, 0, 0, 0, 0, 0, 0, 151, 151, 151, 151, 151, 151, 151, 151, 151,
        151, 151, 151, 117, 117, 117, 117, 151, 151, 151, 151, 151, 151, 255, 0, 0, 0, 0, 0, 0,
        122, 6, 34, 35, 69, 151, 0, 0, 0, 0, 8, 0, 0, 0, 0, 0, 0, 151, 151, 188, 151, 151, 151, 0,
        0, 14, 0, 0, 4, 249, 0, 0, 0, 138, 138, 138, 138, 138, 138, 138, 138, 138, 1, 249,
    ];
    fuzz_stage1(&data);
}

#[test]
fn fuzz_crash_a_line_of_separators_is_not_a_size() {
    // Found by cargo fuzz (size_file): "\n\n;" indexed the first cell of an empty row.
    let e = granpack::sizes::parse_size_file(b"\n\n;", std::path::Path::new("f.csv")).unwrap_err();
    assert!(e.to_string().contains("no sizes"), "{e}");
    let ok =
        granpack::sizes::parse_size_file(b"; \n1e-4\n,,\n2e-4\n", std::path::Path::new("f.csv"))
            .unwrap();
    assert_eq!(ok, granpack::sizes::SizeFile::Radii(vec![1e-4, 2e-4]));
}

#[test]
fn fuzz_crash_front_polyline_with_repose_zero() {
    // Found by cargo fuzz (stage1): "the front crosses itself (segments 1 and 3)".
    let data = [
        58, 0, 0, 0, 0, 0, 0, 0, 0, 0, 151, 151, 151, 151, 151, 151, 151, 151, 151, 100, 104, 104,
        104, 104, 104, 104, 104, 0, 0, 0, 0, 0, 0, 0, 156, 156, 156, 156, 156, 156, 156, 156, 156,
        156, 156, 156, 156, 156, 156, 156, 156, 156, 156, 156, 156, 0, 0, 0, 8, 0, 0, 0, 0, 0, 0,
        151, 151, 188, 151, 151, 0, 14, 0, 151, 0, 0, 4, 249, 0, 0, 0, 1, 249,
    ];
    fuzz_stage1(&data);
}
