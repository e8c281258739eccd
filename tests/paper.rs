//! `granpack tables`: the quick (CI-sized) run writes every table, figure and
//! the README with plausible content; the pieces behave (fits, dump reader,
//! DEM deck); the LAMMPS column runs where `lmp` is installed.

use std::path::{Path, PathBuf};
use std::process::Command;

use granpack::paper;

#[path = "common/scratch.rs"]
mod scratch;

fn tempdir(name: &str) -> scratch::Scratch {
    scratch::Scratch::new("paper", name)
}

/// Rows of a CSV file as maps from the header's names.
fn csv(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{}: {l}", path.display());
            header
                .iter()
                .cloned()
                .zip(cells.iter().map(|c| c.to_string()))
                .collect()
        })
        .collect()
}

fn num(s: &str) -> Option<f64> {
    s.parse().ok()
}

#[test]
fn quick_tables_write_every_file_with_plausible_content() {
    let dir = tempdir("quick");
    let out = dir.join("paper");
    let o = Command::new(env!("CARGO_BIN_EXE_granpack"))
        .args(["tables", "--quick", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "README.md",
        "tables/table1.md",
        "tables/table1.csv",
        "tables/table2.md",
        "tables/table2.csv",
        "tables/table3.md",
        "tables/table3.csv",
        "tables/scaling.csv",
        "tables/fig5.md",
        "tables/fig5.csv",
        "figures/fig5-frictional.svg",
        "figures/fig4a-normal.svg",
        "figures/fig4b-bernoulli.svg",
        "figures/fig4c-exponential.svg",
        "figures/fig4d-uniform.svg",
        "figures/fig6a-laminae.svg",
        "figures/fig6b-graded-up.svg",
        "figures/fig6c-graded-down.svg",
        "figures/force-chains.svg",
        "figures/hist-normal.svg",
    ] {
        let p = out.join(f);
        let len = std::fs::metadata(&p)
            .unwrap_or_else(|_| panic!("{f} missing"))
            .len();
        assert!(len > 100, "{f} is {len} bytes");
        if f.ends_with(".svg") {
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(
                text.starts_with("<svg") && text.trim_end().ends_with("</svg>"),
                "{f}"
            );
        }
    }

    // Table 1: the stage-1 column always has numbers; the granpack column
    // either has numbers or is empty because stage 2 reported why.
    let t1 = csv(&out.join("tables/table1.csv"));
    let row = |q: &str| t1.iter().find(|r| r["quantity"] == q).unwrap().clone();
    let phi_aft = num(&row("packing_fraction")["aft"]).unwrap();
    assert!(phi_aft > 0.7 && phi_aft < 0.9, "stage-1 phi {phi_aft}");
    // Times are measurements, not contracts: the quick sweep's stage-1 runs
    // take well under a millisecond, so on a shared machine their fitted
    // exponent is noise (CI once read 0.38). Checked here: every size was
    // timed and an exponent was fitted; its value is checked at full size
    // (`full_scaling_sweep_is_capped_per_size`) and by the benches.
    let t_aft = num(&row("time")["aft"]).unwrap();
    assert!(t_aft.is_finite() && t_aft > 0.0, "stage-1 time {t_aft}");
    let exponent = num(&row("measured_complexity")["aft"]).unwrap();
    assert!(exponent.is_finite(), "stage-1 exponent {exponent}");
    let sweep = csv(&out.join("tables/scaling.csv"));
    let sizes: Vec<&str> = sweep.iter().map(|r| r["n"].as_str()).collect();
    assert_eq!(sizes, ["200", "600", "2000"]);
    for r in &sweep {
        let t1 = num(&r["time_stage1_s"]).unwrap();
        assert!(t1.is_finite() && t1 > 0.0, "{r:?}");
    }
    assert_eq!(row("gravity_overlaps")["aft"], "false");
    let md1 = std::fs::read_to_string(out.join("tables/table1.md")).unwrap();
    match num(&row("packing_fraction")["granpack"]) {
        Some(phi) => {
            assert!(phi > 0.7 && phi < 0.9, "granpack phi {phi}");
            assert_eq!(row("gravity_overlaps")["granpack"], "true");
            let res = num(&row("max_residual_F_over_mg")["granpack"]).unwrap();
            assert!(res < 1e-6, "residual {res}");
        }
        None => assert!(md1.contains("stage 2 unavailable"), "{md1}"),
    }
    assert!(md1.contains("skipped with --quick") || md1.contains("DEM:"));
    assert!(md1.contains("0.825"), "draft numbers quoted");

    // Table 2: four distributions, stage-1 packing fractions plausible.
    let t2 = csv(&out.join("tables/table2.csv"));
    let names: Vec<&str> = t2.iter().map(|r| r["distribution"].as_str()).collect();
    assert_eq!(names, ["normal", "bernoulli", "exponential", "uniform"]);
    for r in &t2 {
        assert_eq!(r["runs"], "3");
        let phi1 = num(&r["phi_stage1_mean"]).unwrap();
        assert!(phi1 > 0.7 && phi1 < 0.92, "{r:?}");
        if let Some(phi) = num(&r["phi_mean"]) {
            assert!(phi > 0.7 && phi < 0.92, "{r:?}");
            assert!(num(&r["porosity_mean"]).unwrap() > 0.05);
        }
    }

    // Table 3: a k_n sweep over four decades and a mu sweep.
    let t3 = csv(&out.join("tables/table3.csv"));
    let ks: Vec<f64> = t3
        .iter()
        .filter(|r| r["sweep"] == "k_n")
        .map(|r| num(&r["k_n"]).unwrap())
        .collect();
    assert!(
        ks.iter().fold(0.0f64, |a, &b| a.max(b)) / ks.iter().fold(f64::INFINITY, |a, &b| a.min(b))
            >= 1e4
    );
    assert!(t3.iter().any(|r| r["sweep"] == "mu"));
    for r in t3.iter().filter(|r| r["status"] == "converged") {
        let phi = num(&r["packing_fraction"]).unwrap();
        assert!(phi > 0.7 && phi < 0.9, "{r:?}");
        assert!(num(&r["max_overlap_over_r"]).unwrap() > 0.0);
    }
    // Where stage 2 ran, overlaps fall as k_n grows.
    let ov: Vec<(f64, f64)> = t3
        .iter()
        .filter(|r| r["sweep"] == "k_n" && r["status"] == "converged")
        .map(|r| {
            (
                num(&r["k_n"]).unwrap(),
                num(&r["mean_overlap_over_r"]).unwrap(),
            )
        })
        .collect();
    if ov.len() >= 2 {
        let slope = paper::fit_slope(&ov).unwrap();
        assert!(slope < -0.8 && slope > -1.2, "overlap ~ k_n^{slope}");
    }

    // Fig. 5: every model was studied; every listed equilibrium is balanced
    // and was reached by at least one start.
    let f5 = csv(&out.join("tables/fig5.csv"));
    for model in ["bonded", "contact", "frictional"] {
        let md = std::fs::read_to_string(out.join("tables/fig5.md")).unwrap();
        assert!(
            md.contains(&format!("| {model} |")),
            "fig5.md lacks {model}"
        );
    }
    for r in &f5 {
        assert!(num(&r["max_residual"]).unwrap() <= 1e-9, "{r:?}");
        assert!(num(&r["starts_reaching"]).unwrap() >= 1.0, "{r:?}");
    }
    // Frictional starts are loading paths: every one converges here, the
    // first listed equilibrium is 0 r from itself and the others farther
    // than the clustering tolerance.
    let friction: Vec<_> = f5.iter().filter(|r| r["model"] == "frictional").collect();
    assert!(!friction.is_empty());
    let reached: f64 = friction
        .iter()
        .map(|r| num(&r["starts_reaching"]).unwrap())
        .sum();
    assert_eq!(
        reached,
        num(&friction[0]["starts"]).unwrap(),
        "{friction:?}"
    );
    for (k, r) in friction.iter().enumerate() {
        let d = num(&r["distance_to_first_over_r"]).unwrap();
        assert!(if k == 0 { d == 0.0 } else { d > 1e-6 }, "{r:?}");
    }
    let svg = std::fs::read_to_string(out.join("figures/fig5-frictional.svg")).unwrap();
    // The packing's outlines and each equilibrium's disks, one panel each.
    let n5 = 20;
    assert_eq!(
        svg.matches("<circle").count(),
        2 * n5 * friction.len().min(6),
        "panel circles"
    );

    // Scaling: every size has a stage-1 time; a stage-2 cell is a time or says why not.
    for p in csv(&out.join("tables/scaling.csv")) {
        assert!(num(&p["time_stage1_s"]).unwrap() > 0.0);
        assert!(
            num(&p["time_total_s"]).is_some() || !p["status"].is_empty(),
            "{p:?}"
        );
    }

    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    for needle in [
        "tables --quick",
        "solid area fraction",
        "isostatic",
        "Fig. 5: distinct equilibria",
        "Packing fraction across starts",
        "multistart",
        "Table 3",
    ] {
        assert!(readme.contains(needle), "README lacks {needle:?}");
    }
    assert!(!readme.contains("not drawn"), "Fig. 5 is drawn now");
}

#[test]
fn exponent_fit_recovers_a_power_law() {
    let pts: Vec<(usize, f64)> = [1000usize, 10_000, 100_000]
        .iter()
        .map(|&n| (n, 3e-7 * (n as f64).powf(1.3)))
        .collect();
    let (a, lo, hi) = paper::fit_exponent(&pts).unwrap();
    assert!((a - 1.3).abs() < 1e-12 && lo == 1000 && hi == 100_000);
    assert!(paper::fit_exponent(&pts[..1]).is_none());
    assert!((paper::fit_slope(&[(1.0, 2.0), (10.0, 0.2)]).unwrap() + 1.0).abs() < 1e-12);
}

#[test]
fn dump_reader_takes_columns_by_name_and_names_bad_lines() {
    let text = "ITEM: TIMESTEP\n10\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff pp\n0 1\n0 1\n-1 1\n\
ITEM: ATOMS id radius mass x y vx vy fx fy tqz\n1 0.1 2.0 0.5 0.1 0 0 1e-3 -2e-3 0\n2 0.2 3 0.3 0.4 0 0 0 0 1e-9\n";
    let a = paper::read_dump(text).unwrap();
    assert_eq!(a.len(), 2);
    assert_eq!(
        (a[1].id, a[1].r, a[1].m, a[1].y, a[1].tq),
        (2, 0.2, 3.0, 0.4, 1e-9)
    );
    assert_eq!(a[0].f, [1e-3, -2e-3]);
    let bad = text.replace("0.3 0.4", "0.3 oops");
    assert!(paper::read_dump(&bad).unwrap_err().contains("oops"));
    assert!(
        paper::read_dump("ITEM: ATOMS id x y\n")
            .unwrap_err()
            .contains("radius")
    );
}

#[test]
fn lammps_deck_uses_the_beds_material_and_walls() {
    let s = paper::bed_settings(
        50,
        granpack::sizes::DistKind::Normal,
        3,
        granpack::Model::None,
    );
    let (bed, _) = granpack::pipeline::generate(&s, false).unwrap();
    let deck = paper::lammps_deck(&bed, 1e-8, 1e-17, 0.01, 1e-4, 30.0);
    for needle in [
        "units si",
        "dimension 2",
        "atom_style sphere",
        "boundary f f p",
        "pair_style gran/hooke/history 10000.0 2857.142857142857",
        "xplane 0.0",
        "yplane 0.0 NULL",
        "fix twod all enforce2d",
        "fix grav all gravity 9.8 vector 0 -1 0",
        "timer timeout 30 every 500",
        "fix drag all viscous",
        "\nrun 100000",
        "timer timeout off\n",
        "unfix drag\nunfix settle\nunfix keavg\nrun 0\nprint",
        // KE/N averaged over the window (1e-4 s = 10000 steps of 1e-8 s,
        // 80 samples of every 125 steps), checked once per window.
        "fix keavg all ave/time 125 80 10000 v_kepn file dem.ke",
        "variable crit equal f_keavg/",
        "fix settle all halt 10000 v_crit < 1.0 error continue",
    ] {
        assert!(deck.contains(needle), "deck lacks {needle:?}:\n{deck}");
    }
    let start: Vec<[f64; 2]> = bed.disks.iter().map(|d| [d.x, d.y + 1.0]).collect();
    let data = paper::lammps_data(&bed, &start, 2.0);
    assert!(data.contains("50 atoms") && data.contains("Atoms # sphere"));
    assert_eq!(data.lines().filter(|l| l.ends_with(" 0.0")).count(), 50);
    // One atom type per mass class; the deck scales the drag of each.
    let (types, masses) = paper::mass_classes(&bed, 16);
    assert!(data.contains(&format!("{} atom types", masses.len())));
    assert_eq!(
        deck.matches(" scale ").count(),
        2 * masses.len(),
        "a drag scale per class"
    );
    for (d, t) in bed.disks.iter().zip(&types) {
        // The class's mass is within one bin of the disk's own.
        let ratio = d.m / masses[t - 1];
        let bin = (masses[masses.len() - 1] / masses[0]).powf(1.0 / (masses.len() - 1) as f64);
        assert!(ratio <= bin.sqrt() * 1.000001 && ratio >= 1.0 / bin.sqrt() / 1.000001);
    }
}

#[test]
fn pour_start_is_loose_inside_the_box_and_without_overlaps() {
    let s = paper::bed_settings(
        1000,
        granpack::sizes::DistKind::Normal,
        1,
        granpack::Model::None,
    );
    let (bed, _) = granpack::pipeline::generate(&s, false).unwrap();
    let radii: Vec<f64> = bed.disks.iter().map(|d| d.r).collect();
    let w = bed.container.width;
    let (p, top) = paper::pour_start(&radii, w, 0.05);
    assert_eq!(p.len(), radii.len());
    for (i, (a, ra)) in p.iter().zip(&radii).enumerate() {
        assert!(
            a[0] >= *ra && a[0] <= w - ra && a[1] >= *ra,
            "disk {i} outside"
        );
        for (b, rb) in p[..i].iter().zip(&radii) {
            let d = (a[0] - b[0]).hypot(a[1] - b[1]);
            assert!(d >= ra + rb, "disks {i} overlap");
        }
    }
    // Loose but not far from a bed: the start's solid fraction is well
    // below the stage-1 bed's and its top below twice the bed's height.
    let area: f64 = radii.iter().map(|r| std::f64::consts::PI * r * r).sum();
    let fraction = area / (w * top);
    let bed_top = bed.disks.iter().map(|d| d.y + d.r).fold(0.0, f64::max);
    assert!(
        fraction > 0.4 && fraction < 0.75,
        "start fraction {fraction}"
    );
    assert!(top > bed_top && top < 2.0 * bed_top, "{top} vs {bed_top}");
}

#[test]
fn dem_column_runs_where_lammps_is_installed() {
    let Some(lmp) = paper::find_lmp() else {
        eprintln!("lmp not on PATH: skipped");
        return;
    };
    let dir = tempdir("dem");
    let s = paper::bed_settings(
        20,
        granpack::sizes::DistKind::Normal,
        1,
        granpack::Model::None,
    );
    let dem = paper::DemSettings {
        lmp,
        n: 20,
        cap_s: 60.0,
        ke_tol: 1e-8,
        reuse: false,
    };
    let r = paper::run_dem(&s, &dem, &dir).unwrap();
    assert_eq!(r.n, 20);
    assert_eq!(r.lost, 0);
    assert!(r.steps > 0 && r.sim_time_s > 0.0 && r.dt > 0.0);
    assert!(r.wall_s < 60.0 * 1.5 + 60.0);
    // Twenty grains settle well within the cap (KE/N < 1e-8 m g d).
    eprintln!(
        "20-disk pour: settled {}, {:.1} s, {} steps, residual {:.2e}, KE/N {:.2e} m g d",
        r.settled, r.wall_s, r.steps, r.max_residual, r.ke_over_mgd
    );
    assert!(r.settled, "{r:?}");
    assert!(r.ke_over_mgd < 1e-8);
    // Same radii as granpack's bed of the same seed; every grain stays in the box.
    let (bed, _) = granpack::pipeline::generate(&s, false).unwrap();
    for (a, b) in r.bed.disks.iter().zip(&bed.disks) {
        assert_eq!(a.r, b.r);
        assert!(a.x > 0.0 && a.x < bed.container.width && a.y > 0.0);
    }
    assert!(dir.join("in.pour").is_file() && dir.join("dem.log").is_file());
}

/// The complexity sweep at full size (N = 1e3, 1e4, 1e5), each default
/// pipeline run a child `generate` capped at 300 s: every size gets a
/// stage-1 time, and a stage-2 cell that is a time or says why not.
/// Slow (up to ~10 min): `cargo test --release --test paper -- --ignored`.
#[test]
#[ignore]
fn full_scaling_sweep_is_capped_per_size() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_granpack"));
    let t0 = std::time::Instant::now();
    let pts = paper::scaling(&[1000, 10_000, 100_000], 1, 3, 1, 300.0, Some(&exe));
    let secs = t0.elapsed().as_secs_f64();
    for p in &pts {
        eprintln!(
            "N = {}: stage 1 {:.4} s, total {:?}, phi {:?}, {}",
            p.n, p.t1, p.total, p.packing_fraction, p.status
        );
        assert!(p.t1 > 0.0);
        assert!(p.total.is_ok() || !p.status.is_empty());
    }
    // Three capped runs at most, plus stage 1 and process start-up.
    assert!(secs < 3.0 * 300.0 + 120.0, "{secs} s");
    let aft: Vec<(usize, f64)> = pts.iter().map(|p| (p.n, p.t1)).collect();
    let (a, lo, hi) = paper::fit_exponent(&aft).unwrap();
    eprintln!("stage-1 exponent {a:.3} over N = {lo}..{hi}");
    assert!(a > 0.8 && a < 1.6, "stage-1 exponent {a}");
}

/// Fig. 5 at full size (the paper run's settings), for timing and a look.
/// Slow (several minutes): `cargo test --release --test paper -- --ignored`.
#[test]
#[ignore]
fn full_figure5_runs_every_model() {
    let dir = tempdir("fig5");
    std::fs::create_dir_all(dir.join("figures")).unwrap();
    let ts = paper::TablesSettings::full(dir.to_path_buf());
    let t0 = std::time::Instant::now();
    let f = paper::figure5(&ts).unwrap();
    let mut md = Vec::new();
    paper::write_fig5_md(&f, &mut md).unwrap();
    eprintln!(
        "{}\n{:.0} s",
        String::from_utf8_lossy(&md),
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(f.models.len(), 3);
    let fric = f
        .models
        .iter()
        .find(|m| m.model == granpack::Model::Frictional);
    let r = fric.unwrap().report.as_ref().unwrap();
    // Loading paths reach distinct equilibria; the default solve's (the
    // statically admissible forces of least energy) is the lowest.
    assert!(r.equilibria.len() >= 2, "{:?}", r.equilibria);
    let first = r.equilibria.iter().find(|e| e.first_start == 0).unwrap();
    assert!(
        r.equilibria
            .iter()
            .all(|e| e.energy >= first.energy * (1.0 - 1e-9))
    );
}
