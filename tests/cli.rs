//! The command line: exit codes, one-line errors, no lost work, determinism.

use std::path::Path;
use std::process::{Command, Output};

/// Runs granpack in `dir`; a run that takes longer than two minutes is
/// killed and fails the test (no case may hang).
fn granpack(dir: &Path, args: &[&str]) -> Output {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_granpack"))
        .current_dir(dir)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            r.read_to_end(&mut buf).unwrap();
            buf
        })
    };
    let (out, err) = (
        drain(Box::new(child.stdout.take().unwrap())),
        drain(Box::new(child.stderr.take().unwrap())),
    );
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if std::time::Instant::now() > deadline {
            child.kill().unwrap();
            panic!("granpack {args:?} did not finish within 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

#[path = "common/scratch.rs"]
mod scratch;

fn tempdir(name: &str) -> scratch::Scratch {
    scratch::Scratch::new("cli", name)
}

#[test]
fn bad_input_exits_2_with_one_line_and_writes_nothing() {
    let dir = tempdir("bad");
    std::fs::write(dir.join("empty.txt"), "").unwrap();
    std::fs::write(dir.join("neg.txt"), "1e-4\n-2e-4\n").unwrap();
    std::fs::write(dir.join("cols.txt"), "1e-4,50,3\n").unwrap();
    std::fs::write(dir.join("sieve.csv"), "0.2mm,10\n0.4mm,5\n").unwrap();
    std::fs::write(dir.join("notjson.json"), "hello").unwrap();
    std::fs::write(dir.join("binary.txt"), [0u8, 159, 146, 150]).unwrap();
    std::fs::write(dir.join("truncated.csv"), "0.2mm,0\n0.4mm\n0.8mm,100\n").unwrap();
    std::fs::write(dir.join("word.txt"), "1e-4\nabc\n").unwrap();
    std::fs::write(dir.join("over.csv"), "0.2mm,0\n0.4mm,50\n0.8mm,120\n").unwrap();
    std::fs::write(dir.join("outside.txt"), "1e-4\n2e-4\n").unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--rmin", "40uu"], "--rmin"),
        (&["--rmin", "1e400"], "--rmin"),
        (&["--rmin", "-1um"], "--rmin"),
        (&["--rmin", "0"], "--rmin"),
        (&["--rmax", "nan"], "--rmax"),
        (&["--rmin", "1mm", "--rmax", "0.5mm"], "--rmin"),
        (&["--width", "0.5mm"], "--width"),
        (&["--n", "0"], "--n"),
        (&["--n", "1000000000"], "--n"),
        (&["--dist", "gamma"], "--dist"),
        (&["--order", "random"], "--order"),
        (&["--model", "viscous"], "--model"),
        (&["--solver", "cg"], "--solver"),
        (&["--repose", "91"], "--repose"),
        (&["--repose", "-1"], "--repose"),
        (&["--mu", "-0.1"], "--mu"),
        (&["--k-n", "0"], "--k-n"),
        (&["--sd", "0"], "--sd"),
        (&["--dist", "bernoulli", "--p", "1.5"], "--p"),
        (&["--dist", "file:missing.txt"], "missing.txt"),
        (&["--dist", "file:empty.txt"], "empty.txt"),
        (&["--dist", "file:neg.txt"], "neg.txt line 2"),
        (&["--dist", "file:cols.txt"], "cols.txt line 1"),
        (&["--dist", "file:sieve.csv"], "sieve.csv line"),
        (&["--dist", "file:binary.txt"], "binary.txt"),
        (&["--dist", "file:truncated.csv"], "truncated.csv line 2"),
        (&["--dist", "file:word.txt"], "word.txt line 2"),
        (&["--dist", "file:over.csv"], "over.csv line 3"),
        (
            &["--dist", "file:outside.txt", "--rmin", "150um"],
            "outside [rmin, rmax]",
        ),
        (&["--from", "notjson.json"], "notjson.json"),
        (&["--out", "no/such/dir/bed.json"], "no/such/dir/bed.json"),
        (&["--out", "bed.xyz"], "bed.xyz"),
    ];
    for (args, needle) in cases {
        let mut full = vec!["generate", "--model", "none", "-q"];
        full.extend_from_slice(args);
        if !args.contains(&"--out") {
            full.extend_from_slice(&["--out", "out.json"]);
        }
        let out = granpack(&dir, &full);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(
            err.contains(needle),
            "{args:?}: message does not name {needle}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!dir.join("out.json").exists(), "{args:?}: wrote output");
    }
    // Bad bed files for verify and render.
    for cmd in ["verify", "render"] {
        let out = granpack(&dir, &[cmd, "notjson.json"]);
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("not a granpack bed file"));
    }
}

#[test]
fn a_failing_run_leaves_an_earlier_result_untouched() {
    let dir = tempdir("keep");
    let ok = granpack(
        &dir,
        &[
            "generate",
            "--model",
            "none",
            "--n",
            "200",
            "--out",
            "bed.json",
            "--no-timing",
            "-q",
        ],
    );
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let before = std::fs::read(dir.join("bed.json")).unwrap();
    let bad = granpack(
        &dir,
        &[
            "generate", "--model", "none", "--n", "200", "--width", "1um", "--out", "bed.json",
        ],
    );
    assert_eq!(bad.status.code(), Some(2));
    assert_eq!(std::fs::read(dir.join("bed.json")).unwrap(), before);
    // No temporary files are left behind.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

/// A frictional bed stopped before it converged names the disks to look at:
/// the worst balanced and the farthest moved. On this bed after one
/// re-linearisation the farthest moved is disk 433, a light disk in a
/// nearly straight chain of sticking contacts (README, "What unravels
/// exponential 2000 seed 2"), and the worst balanced disk 1458 (until
/// session 15, when the increment stopped dilating sliding contacts, 433
/// led both lists).
#[test]
fn a_bed_stopped_before_equilibrium_names_its_worst_disks() {
    let dir = tempdir("worst-disks");
    let o = granpack(
        &dir,
        &[
            "generate",
            "--dist",
            "exponential",
            "--n",
            "2000",
            "--seed",
            "2",
            "--max-iter",
            "1",
            "--no-timing",
            "--out",
            "b.json",
        ],
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(3), "{out}");
    assert!(
        out.contains("worst balanced: 1458 (") && out.contains("largest moves: 433 ("),
        "{out}"
    );
    let bed = granpack::io::read_bed(&dir.join("b.json")).unwrap();
    assert_eq!(bed.metrics.status.as_deref(), Some("max-iterations"));
    let d = bed.metrics.diagnostics.as_ref().expect("diagnostics");
    let worst = d["worst_balanced"].as_array().expect("listed");
    assert_eq!(worst.len(), 5);
    // The solver's own account agrees with the residual measured from the file.
    let top = worst[0]["residual"].as_f64().unwrap();
    let max = bed.metrics.max_residual.unwrap();
    assert!((top - max).abs() <= 1e-9 * max, "{top} vs {max}");
}

/// A bed that cannot stand says so on the terminal, naming the disks that
/// fall (here one disk of a uniform Table-2 bed; the bimodal bed this test
/// used until session 22 stands with the wider near pairs now), and exits 3
/// with the bed written.
#[test]
fn an_infeasible_bed_names_its_falling_disks() {
    let dir = tempdir("infeasible-summary");
    let o = granpack(
        &dir,
        &[
            "generate",
            "--dist",
            "uniform",
            "--seed",
            "8196980753821780235",
            "--no-timing",
            "--out",
            "b.json",
        ],
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(3), "{out}");
    assert!(
        out.contains("cannot stand at mu = 0.577") && out.contains("1 disk(s) fall (964)"),
        "{out}"
    );
    assert!(dir.join("b.json").exists());
}

/// The solvers log wall-clock times in their diagnostics; `--no-timing`
/// leaves them out too, so a relaxed bed is reproducible byte for byte.
#[test]
fn relaxed_beds_are_byte_identical_without_timing() {
    let dir = tempdir("det-relaxed");
    let run = || {
        let o = granpack(
            &dir,
            &[
                "generate",
                "--n",
                "300",
                "--seed",
                "5",
                "--no-timing",
                "-q",
                "--out",
                "b.json",
            ],
        );
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    run();
    std::fs::rename(dir.join("b.json"), dir.join("a.json")).unwrap();
    run();
    let a = std::fs::read_to_string(dir.join("a.json")).unwrap();
    assert!(
        a.contains("\"diagnostics\""),
        "a relaxed bed has diagnostics"
    );
    assert!(!a.contains("\"time_s\""), "no solver times");
    assert_eq!(a, std::fs::read_to_string(dir.join("b.json")).unwrap());
}

#[test]
fn same_seed_gives_byte_identical_files_and_from_reproduces_the_bed() {
    let dir = tempdir("det");
    let args = [
        "generate",
        "--model",
        "none",
        "--n",
        "500",
        "--dist",
        "uniform",
        "--seed",
        "7",
        "--no-timing",
        "-q",
    ];
    let run = |out: &str, threads: &str| {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--out", out]);
        let o = Command::new(env!("CARGO_BIN_EXE_granpack"))
            .current_dir(&dir)
            .env("RAYON_NUM_THREADS", threads)
            .args(&a)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(0));
    };
    run("a.json", "1");
    std::fs::rename(dir.join("a.json"), dir.join("first.json")).unwrap();
    run("a.json", "2");
    assert_eq!(
        std::fs::read(dir.join("first.json")).unwrap(),
        std::fs::read(dir.join("a.json")).unwrap()
    );
    let o = granpack(
        &dir,
        &[
            "generate",
            "--from",
            "first.json",
            "--out",
            "again.json",
            "--no-timing",
            "-q",
        ],
    );
    assert_eq!(o.status.code(), Some(0));
    let (a, b) = (
        granpack::io::read_bed(&dir.join("first.json")).unwrap(),
        granpack::io::read_bed(&dir.join("again.json")).unwrap(),
    );
    assert_eq!(a.disks, b.disks);
    assert_eq!(a.metrics, b.metrics);
    assert_eq!(a.provenance.settings, b.provenance.settings);
}

#[test]
fn generate_writes_json_csv_svg_and_render_and_verify_read_them() {
    let dir = tempdir("formats");
    let o = granpack(
        &dir,
        &[
            "generate", "--model", "none", "--n", "300", "--out", "bed.json", "--out", "bed.csv",
            "--svg", "bed.svg",
        ],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(
        summary.contains("300 disks") && summary.contains("packing fraction"),
        "{summary}"
    );
    let csv = std::fs::read_to_string(dir.join("bed.csv")).unwrap();
    assert_eq!(csv.lines().count(), 301);
    assert!(csv.starts_with("id,x,y,r,m,support_left,support_right"));
    assert!(
        std::fs::read_to_string(dir.join("bed-contacts.csv"))
            .unwrap()
            .starts_with("i,j,overlap,force,tangential")
    );
    let svg = std::fs::read_to_string(dir.join("bed.svg")).unwrap();
    assert_eq!(svg.matches("<circle").count(), 300);
    let v = granpack(&dir, &["verify", "bed.json"]);
    assert_eq!(
        v.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&v.stdout)
    );
    assert!(String::from_utf8_lossy(&v.stdout).starts_with("ok: 300 disks"));
    let r = granpack(&dir, &["render", "bed.json", "--out", "again.svg"]);
    assert_eq!(r.status.code(), Some(0));
    assert_eq!(
        std::fs::read_to_string(dir.join("again.svg"))
            .unwrap()
            .matches("<circle")
            .count(),
        300
    );
}

#[test]
fn generate_names_every_file_it_wrote_including_the_lammps_deck() {
    let dir = tempdir("wrote");
    let o = granpack(
        &dir,
        &[
            "generate", "--model", "none", "--n", "50", "--out", "x.data", "--out", "y.in",
            "--out", "t.csv",
        ],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("wrote "))
        .unwrap_or_else(|| panic!("no wrote line: {stdout}"));
    let listed: Vec<&str> = line.split(", ").collect();
    assert_eq!(
        listed,
        [
            "x.data",
            "x.in",
            "y.data",
            "y.in",
            "t.csv",
            "t-contacts.csv"
        ],
        "{stdout}"
    );
    for f in &listed {
        assert!(dir.join(f).is_file(), "{f} listed but not written");
    }
    // Nothing written that the line leaves out.
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let mut want: Vec<String> = listed.iter().map(|s| s.to_string()).collect();
    want.sort();
    assert_eq!(on_disk, want);
}

#[test]
fn verify_finds_a_tampered_bed() {
    let dir = tempdir("tamper");
    assert_eq!(
        granpack(
            &dir,
            &[
                "generate", "--model", "none", "--n", "300", "--out", "bed.json", "-q"
            ]
        )
        .status
        .code(),
        Some(0)
    );
    let mut bed = granpack::io::read_bed(&dir.join("bed.json")).unwrap();
    bed.disks[10].x = bed.disks[11].x; // two disks now overlap
    bed.disks[10].y = bed.disks[11].y + 0.1 * bed.disks[11].r;
    granpack::io::write_bed(&bed, &dir.join("bad.json")).unwrap();
    let v = granpack(&dir, &["verify", "bad.json"]);
    assert_eq!(v.status.code(), Some(1));
    let line = String::from_utf8_lossy(&v.stdout);
    assert!(
        line.starts_with("violation:") && line.trim_end().lines().count() == 1,
        "{line}"
    );

    // A disk typed (or flung by a failed solve) far above the container is
    // a violation, not a panic of the neighbour grid.
    let mut bed = granpack::io::read_bed(&dir.join("bed.json")).unwrap();
    bed.disks[3].y = 1e300;
    granpack::io::write_bed(&bed, &dir.join("far.json")).unwrap();
    let v = granpack(&dir, &["verify", "far.json"]);
    assert_eq!(
        v.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&v.stderr)
    );
    assert!(String::from_utf8_lossy(&v.stdout).starts_with("violation:"));
}

#[test]
fn four_shards_merged_equal_one_ensemble_byte_for_byte_whatever_the_threads() {
    let dir = tempdir("ensemble");
    let base = [
        "ensemble",
        "--runs",
        "12",
        "--model",
        "none",
        "--n",
        "300",
        "--seed",
        "5",
        "--no-timing",
        "-q",
    ];
    let run = |extra: &[&str], threads: &str| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        let o = Command::new(env!("CARGO_BIN_EXE_granpack"))
            .current_dir(&dir)
            .env("RAYON_NUM_THREADS", threads)
            .args(&a)
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    run(&["--csv", "one.csv"], "2");
    run(&["--csv", "one-thread.csv"], "1");
    for k in 1..=4 {
        run(
            &["--shard", &format!("{k}/4"), "--csv", &format!("s{k}.csv")],
            "2",
        );
    }
    let o = granpack(
        &dir,
        &[
            "ensemble-merge",
            "s1.csv",
            "s2.csv",
            "s3.csv",
            "s4.csv",
            "--csv",
            "merged.csv",
        ],
    );
    assert_eq!(o.status.code(), Some(0));
    let one = std::fs::read(dir.join("one.csv")).unwrap();
    assert_eq!(one, std::fs::read(dir.join("merged.csv")).unwrap());
    assert_eq!(one, std::fs::read(dir.join("one-thread.csv")).unwrap());
    let text = String::from_utf8(one).unwrap();
    assert_eq!(text.lines().count(), 13);
    // Every run's seed is recorded and distinct.
    let seeds: std::collections::HashSet<_> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().to_string())
        .collect();
    assert_eq!(seeds.len(), 12);
    assert!(
        std::fs::read_to_string(dir.join("one.svg"))
            .unwrap()
            .contains("<svg")
    );
    assert_eq!(
        granpack(&dir, &["ensemble", "--runs", "4", "--shard", "5/4"])
            .status
            .code(),
        Some(2)
    );
}

#[test]
fn bad_bed_files_and_unwritable_outputs_exit_2_with_one_line() {
    let dir = tempdir("badbeds");
    assert_eq!(
        granpack(
            &dir,
            &[
                "generate",
                "--model",
                "none",
                "--n",
                "50",
                "--out",
                "good.json",
                "-q"
            ]
        )
        .status
        .code(),
        Some(0)
    );
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("good.json")).unwrap()).unwrap();
    type Change = Box<dyn Fn(&mut serde_json::Value)>;
    let variants: Vec<(&str, Change, &str)> = vec![
        (
            "schema.json",
            Box::new(|v| v["schema"] = "granpack-bed/9".into()),
            "schema",
        ),
        (
            "missing.json",
            Box::new(|v| {
                v.as_object_mut()
                    .unwrap()
                    .remove("disks")
                    .map(|_| ())
                    .unwrap()
            }),
            "disks",
        ),
        (
            "noradius.json",
            Box::new(|v| {
                v["disks"][3]
                    .as_object_mut()
                    .unwrap()
                    .remove("r")
                    .map(|_| ())
                    .unwrap()
            }),
            "`r`",
        ),
        (
            "forward.json",
            Box::new(|v| v["disks"][3]["supports"][0] = 40.into()),
            "disk 3 has support 40",
        ),
        (
            "wall.json",
            Box::new(|v| v["disks"][0]["supports"][0] = "ceiling".into()),
            "not a valid",
        ),
        (
            "negative.json",
            Box::new(|v| v["disks"][5]["r"] = (-1.0).into()),
            "disk 5",
        ),
        (
            "contact.json",
            Box::new(|v| v["contacts"][0]["j"] = 9999.into()),
            "contact 0",
        ),
    ];
    for (name, change, _) in &variants {
        let mut v = good.clone();
        change(&mut v);
        std::fs::write(dir.join(name), serde_json::to_string(&v).unwrap()).unwrap();
    }
    // Non-finite numbers are not JSON; an overflowing literal must not read as inf.
    let text = std::fs::read_to_string(dir.join("good.json")).unwrap();
    let x0 = format!("{:?}", good["disks"][0]["x"].as_f64().unwrap());
    std::fs::write(dir.join("inf.json"), text.replacen(&x0, "1e999", 1)).unwrap();
    std::fs::write(dir.join("nan.json"), text.replacen(&x0, "NaN", 1)).unwrap();
    let mut cases: Vec<(String, String)> = variants
        .iter()
        .map(|(n, _, needle)| (n.to_string(), needle.to_string()))
        .collect();
    cases.push(("inf.json".into(), "inf.json".into()));
    cases.push(("nan.json".into(), "inf.json".replace("inf", "nan")));
    for (name, needle) in &cases {
        for cmd in ["verify", "render"] {
            let out = granpack(&dir, &[cmd, name]);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{cmd} {name}: {err}");
            assert_eq!(err.trim_end().lines().count(), 1, "{cmd} {name}: {err}");
            assert!(
                err.contains(needle.as_str()),
                "{cmd} {name}: {err} does not name {needle}"
            );
            assert!(!err.contains("panicked"));
        }
        assert!(
            !dir.join(name.replace(".json", ".svg")).exists(),
            "render wrote a picture of a bad bed"
        );
    }
    // Outputs: a full disk, and a directory where nothing can be created.
    for (out, needle) in [
        ("/dev/full", "No space left"),
        ("/proc/granpack-test.json", "/proc/granpack-test.json"),
    ] {
        let o = granpack(
            &dir,
            &[
                "generate", "--model", "none", "--n", "50", "--out", out, "-q",
            ],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{out}: {err}");
        assert!(
            err.contains(needle) && err.trim_end().lines().count() == 1,
            "{out}: {err}"
        );
    }
    let meta = std::fs::metadata("/dev/full").unwrap();
    assert!(!meta.is_file(), "/dev/full must stay a device");
}

#[test]
fn every_model_writes_a_relaxed_bed_that_verify_accepts() {
    let dir = tempdir("models");
    let cases: &[(&str, &[&str])] = &[
        ("frictional", &["--n", "150"]),
        ("frictional-qp", &["--n", "100", "--solver", "qp"]),
        ("contact", &["--n", "40", "--model", "contact"]),
        ("rigid", &["--n", "40", "--model", "contact", "--rigid"]),
        (
            "bonded",
            &["--n", "40", "--model", "bonded", "--bonded-walls"],
        ),
    ];
    for (name, args) in cases {
        let out = format!("{name}.json");
        let mut a = vec!["generate", "--out", out.as_str(), "-q"];
        a.extend_from_slice(args);
        let o = granpack(&dir, &a);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let bed = granpack::io::read_bed(&dir.join(&out)).unwrap();
        assert_eq!(bed.metrics.status.as_deref(), Some("converged"), "{name}");
        assert!(bed.metrics.max_residual.unwrap() <= 1e-9, "{name}");
        let v = granpack(&dir, &["verify", &out]);
        let line = String::from_utf8_lossy(&v.stdout);
        assert_eq!(v.status.code(), Some(0), "{name}: {line}");
        assert!(line.starts_with("ok:"), "{name}: {line}");
    }
}

#[test]
fn extreme_stiffness_and_friction_give_a_valid_bed_or_a_clear_status() {
    let dir = tempdir("extreme2");
    // k_n r / (m g) from ~1e2 to ~1e12 for the default sizes (mean r 220 um).
    for kn in ["0.5", "50", "5e3", "5e5", "5e7", "5e9"] {
        let o = granpack(
            &dir,
            &[
                "generate",
                "--n",
                "60",
                "--k-n",
                kn,
                "--out",
                "kn.json",
                "-q",
                "--no-timing",
            ],
        );
        assert_eq!(
            o.status.code(),
            Some(0),
            "k_n {kn}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let v = granpack(&dir, &["verify", "kn.json"]);
        assert_eq!(
            v.status.code(),
            Some(0),
            "k_n {kn}: {}",
            String::from_utf8_lossy(&v.stdout)
        );
    }
    let o = granpack(
        &dir,
        &[
            "generate",
            "--n",
            "60",
            "--mu",
            "10",
            "--out",
            "mu10.json",
            "-q",
        ],
    );
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(
        granpack(&dir, &["verify", "mu10.json"]).status.code(),
        Some(0)
    );
    // Without friction the isostatic stage-1 network cannot stand: a status, exit 3, the bed still written.
    let o = granpack(
        &dir,
        &[
            "generate", "--n", "60", "--mu", "0", "--out", "mu0.json", "-q",
        ],
    );
    assert_eq!(o.status.code(), Some(3));
    let bed = granpack::io::read_bed(&dir.join("mu0.json")).unwrap();
    assert_eq!(bed.metrics.status.as_deref(), Some("infeasible"));
    let text = std::fs::read_to_string(dir.join("mu0.json")).unwrap();
    assert!(!text.contains("NaN") && !text.contains("inf\""));
}

/// A fresh directory holding the stage-1 packing `p.json` of `n` disks.
fn packing_dir(name: &str, n: usize) -> scratch::Scratch {
    let dir = tempdir(name);
    let n = n.to_string();
    let o = granpack(
        &dir,
        &["generate", "--n", &n, "--model", "none", "--out", "p.json"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    dir
}

/// `multistart` displaces frictional starts at the scale of the overlaps
/// unless told otherwise (0.05 r breaks its packings), the other models by
/// 0.05 r, and the report records what it ran.
#[test]
fn multistart_picks_the_start_amplitude_by_model_and_records_it() {
    let dir = packing_dir("multistart-amplitude", 20);
    let report = |args: &[&str]| -> serde_json::Value {
        let mut all = vec!["multistart", "p.json", "--starts", "2", "--out", "ms.json"];
        all.extend_from_slice(args);
        let o = granpack(&dir, &all);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(dir.join("ms.json")).unwrap()).unwrap()
    };
    let fric = report(&["--model", "frictional"]);
    assert_eq!(fric["amplitude"], 1e-5);
    assert_eq!(fric["starts"], 2);
    assert_eq!(fric["unconverged"], 0, "{fric}");
    assert_eq!(report(&["--model", "contact"])["amplitude"], 0.05);
    let chosen = report(&[
        "--model",
        "frictional",
        "--amplitude",
        "1e-6",
        "--seed",
        "7",
    ]);
    assert_eq!(chosen["amplitude"], 1e-6);
    assert_eq!(chosen["seed"], 7);
}

/// The starts are solved in parallel and clustered in start order: the
/// report is the same byte for byte whatever the thread count.
#[test]
fn multistart_reports_the_same_whatever_the_threads() {
    let dir = packing_dir("multistart-threads", 30);
    let run = |model: &str, out: &str, threads: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_granpack"))
            .current_dir(&dir)
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "multistart",
                "p.json",
                "--starts",
                "4",
                "--model",
                model,
                "--out",
                out,
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(dir.join(out)).unwrap()
    };
    for model in ["frictional", "bonded"] {
        assert_eq!(
            run(model, "one.json", "1"),
            run(model, "two.json", "2"),
            "{model}"
        );
    }
}
