//! The `granpack` command: a thin layer over the library. Exit codes: 0
//! success, 1 `verify` found a violation, 2 bad input, 3 the solver did not
//! reach its tolerance (the bed is still written, with its status).

mod cli;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

use cli::{
    Cli, Command, EnsembleArgs, GenerateArgs, MergeArgs, MultistartArgs, RenderArgs, TablesArgs,
    VerifyArgs,
};
use granpack::equilibrium::Status;
use granpack::pipeline::GenerateSettings;

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // One line naming the problem (clap's first line), exit 2.
            let text = e.render().to_string();
            let line = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("invalid arguments");
            eprintln!("granpack: {}", line.trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            // Library errors carry their cause in their message: print the outer one.
            eprintln!("granpack: {}", e.to_string().replace('\n', " "));
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Generate(args) => generate(&args),
        Command::Verify(args) => verify(&args),
        Command::Render(args) => render(&args),
        Command::Ensemble(args) => ensemble(&args),
        Command::EnsembleMerge(args) => ensemble_merge(&args),
        Command::Tables(args) => tables(&args),
        Command::Multistart(args) => multistart(&args),
    }
}

fn generate(args: &GenerateArgs) -> Result<ExitCode> {
    let base = match &args.from {
        Some(path) => {
            let bed = granpack::io::read_bed(path)?;
            bed.provenance
                .settings
                .with_context(|| format!("{}: records no settings to re-run", path.display()))?
        }
        None => GenerateSettings::default(),
    };
    let settings = args.bed.apply(base)?;
    let mut outs: Vec<PathBuf> = args.out.clone();
    let svg = match (&args.svg, outs.is_empty()) {
        (Some(p), _) => Some(p.clone()),
        (None, true) => Some(PathBuf::from("bed.svg")),
        (None, false) => None,
    };
    if outs.is_empty() {
        outs.push(PathBuf::from("bed.json"));
    }
    for p in outs.iter().chain(svg.iter()) {
        granpack::io::Format::from_path(p)?;
    }
    let (mut bed, status) = granpack::pipeline::generate(&settings, !args.no_timing)?;
    bed.provenance.command = std::env::args().collect::<Vec<_>>().join(" ");
    for p in &outs {
        granpack::io::write_bed(&bed, p)?;
    }
    if let Some(p) = &svg {
        granpack::io::write_atomic(p, |w| {
            granpack::io::svg::write(&bed, &granpack::io::svg::SvgOptions::default(), w)
        })?;
    }
    if !args.quiet {
        print_summary(&bed);
        let written: Vec<_> = outs
            .iter()
            .flat_map(|p| cli::files_written(p))
            .chain(svg.iter().cloned())
            .map(|p| p.display().to_string())
            .collect();
        println!("wrote {}", written.join(", "));
    }
    Ok(match status {
        Some(s) if s != Status::Converged => ExitCode::from(3),
        _ => ExitCode::SUCCESS,
    })
}

fn print_summary(bed: &granpack::Bed) {
    let m = &bed.metrics;
    let phi = m
        .packing_fraction
        .map_or("n/a (bed too small for the window)".to_string(), |p| {
            format!("{p:.4} (porosity {:.4})", 1.0 - p)
        });
    println!(
        "{} disks, W = {:.5} m, h = {:.5} m, packing fraction {phi}, coordination {:.3}{}",
        m.n_disks,
        bed.container.width,
        m.bed_height,
        m.coordination_number,
        m.time_stage1_s
            .map_or(String::new(), |t| format!(", stage 1 {:.1} ms", t * 1e3))
    );
    if let Some(status) = &m.status {
        println!(
            "stage 2: {}/{} {status} after {} iterations, max residual {:.2e}, max overlap/r {:.2e}, mean overlap/r {:.2e}{}{}",
            bed.model.name(),
            m.solver.as_deref().unwrap_or("?"),
            m.iterations.unwrap_or(0),
            m.max_residual.unwrap_or(f64::NAN),
            m.max_overlap_over_r.unwrap_or(0.0),
            m.mean_overlap_over_r.unwrap_or(0.0),
            m.friction_limit_share.map_or(String::new(), |s| format!(
                ", {:.1} % at the friction limit",
                100.0 * s
            )),
            m.time_stage2_s
                .map_or(String::new(), |t| format!(", {:.1} ms", t * 1e3))
        );
        let d = m.diagnostics.as_ref();
        let list = |key: &str| {
            d.and_then(|d| d.get(key))
                .and_then(|v| v.as_array())
                .map(|a| a.iter().filter_map(|v| v.as_u64()).collect::<Vec<_>>())
        };
        if status == "infeasible" {
            let moved = list("infeasible_disks").unwrap_or_default();
            let falling = list("falling_disks").unwrap_or_default();
            let shown: Vec<String> = falling.iter().take(10).map(|k| k.to_string()).collect();
            println!(
                "cannot stand at mu = {:.3}: {} disk(s) fall ({}{}), {} move with them (certificate in the diagnostics)",
                bed.material.mu,
                falling.len(),
                shown.join(", "),
                if falling.len() > shown.len() {
                    ", ..."
                } else {
                    ""
                },
                moved.len().saturating_sub(falling.len()),
            );
        } else if let Some(why) = d.and_then(|d| d.get("failure")).and_then(|v| v.as_str()) {
            println!("why: {why}");
        }
        // Where a failed frictional solve left the bed: the disks to look at.
        let disks = |key: &str, value: &str, unit: &str| -> Option<String> {
            let listed = d?.get(key)?.as_array()?;
            let shown: Vec<String> = listed
                .iter()
                .filter_map(|e| {
                    Some(format!(
                        "{} ({:.1e}{unit})",
                        e["disk"].as_u64()?,
                        e[value].as_f64()?
                    ))
                })
                .collect();
            Some(shown.join(", "))
        };
        if let (Some(worst), Some(moved)) = (
            disks("worst_balanced", "residual", " m g"),
            disks("largest_moves", "move_over_r", " r"),
        ) {
            println!("worst balanced: {worst}; largest moves: {moved}");
        }
    }
}

fn verify(args: &VerifyArgs) -> Result<ExitCode> {
    let bed = granpack::io::read_bed(&args.bed)?;
    let report =
        granpack::verify::verify(&bed, &granpack::verify::VerifySettings { tol: args.tol });
    println!("{}", report.summary());
    Ok(if report.violations.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn render(args: &RenderArgs) -> Result<ExitCode> {
    let bed = granpack::io::read_bed(&args.bed)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.bed.with_extension("svg"));
    let opt = granpack::io::svg::SvgOptions {
        forces: args.forces,
        ..Default::default()
    };
    granpack::io::write_atomic(&out, |w| granpack::io::svg::write(&bed, &opt, w))?;
    println!("wrote {}", display(&out));
    Ok(ExitCode::SUCCESS)
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

fn ensemble(args: &EnsembleArgs) -> Result<ExitCode> {
    let settings = args.bed.apply(GenerateSettings::default())?;
    let shard = match &args.shard {
        Some(s) => granpack::ensemble::Shard::parse(s)?,
        None => granpack::ensemble::Shard::ALL,
    };
    let hist = args
        .hist
        .clone()
        .unwrap_or_else(|| args.csv.with_extension("svg"));
    granpack::io::Format::from_path(&hist)?;
    let mine = (0..args.runs).filter(|&i| shard.contains(i)).count() as u64;
    // A progress bar on a terminal only (indicatif hides it otherwise).
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(mine)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let records =
        granpack::ensemble::run(&settings, args.runs, shard, !args.no_timing, &|| bar.inc(1))?;
    bar.finish_and_clear();
    finish_ensemble(&records, &args.csv, &hist, args.quiet)
}

fn ensemble_merge(args: &MergeArgs) -> Result<ExitCode> {
    let parts = args
        .tables
        .iter()
        .map(|p| granpack::ensemble::read_csv(p))
        .collect::<granpack::Result<Vec<_>>>()?;
    let records = granpack::ensemble::merge(parts)?;
    let hist = args
        .hist
        .clone()
        .unwrap_or_else(|| args.csv.with_extension("svg"));
    finish_ensemble(&records, &args.csv, &hist, false)
}

fn finish_ensemble(
    records: &[granpack::ensemble::RunRecord],
    csv: &Path,
    hist: &Path,
    quiet: bool,
) -> Result<ExitCode> {
    granpack::io::write_atomic(csv, |w| granpack::ensemble::write_csv(records, w))?;
    let phi: Vec<f64> = records.iter().filter_map(|r| r.packing_fraction).collect();
    granpack::io::write_atomic(hist, |w| {
        granpack::io::plot::histogram(
            &phi,
            "packing fraction",
            "packing fraction over front seeds",
            w,
        )
    })?;
    if !quiet {
        print!("{}", granpack::ensemble::summary_text(records));
        println!("wrote {}, {}", display(csv), display(hist));
    }
    Ok(ExitCode::SUCCESS)
}

fn tables(args: &TablesArgs) -> Result<ExitCode> {
    use granpack::paper::{DemSettings, TablesSettings, find_lmp};
    let mut ts = if args.quick {
        TablesSettings::quick(args.out.clone())
    } else {
        TablesSettings::full(args.out.clone())
    };
    if let Some(s) = args.seeds {
        ts.seeds = s;
    }
    if let Some(max) = args.max_n {
        ts.scaling_n.retain(|&n| n <= max);
    }
    if let Some(b) = args.scaling_budget {
        ts.scaling_budget_s = b;
    }
    // Scaling points run as child `generate`s of this binary, so a slow
    // stage 2 is stopped at the cap instead of hanging the table.
    ts.exe = std::env::current_exe().ok();
    ts.command = std::env::args()
        .skip(1)
        .fold("granpack".to_string(), |a, b| a + " " + &b);
    let dem_wanted = !args.no_dem && (!args.quick || args.dem_n.is_some());
    match (dem_wanted, find_lmp()) {
        (true, Some(lmp)) => {
            ts.dem = Some(DemSettings {
                lmp,
                n: args.dem_n.unwrap_or(ts.n),
                cap_s: args.dem_cap,
                ke_tol: 1e-8,
                reuse: args.reuse_dem,
            });
        }
        (true, None) => ts.dem_skipped = "lmp not found on PATH".into(),
        (false, _) if args.no_dem => ts.dem_skipped = "skipped with --no-dem".into(),
        (false, _) => {}
    }
    let report = granpack::paper::run(&ts, &mut |line| eprintln!("tables: {line}"))?;
    println!(
        "wrote {} files under {} in {:.1} s",
        report.files.len(),
        display(&ts.out),
        report.seconds
    );
    Ok(ExitCode::SUCCESS)
}

fn multistart(args: &MultistartArgs) -> Result<ExitCode> {
    let bed = granpack::io::read_bed(&args.bed)?;
    let model = args
        .model
        .map_or(granpack::Model::Bonded, cli::ModelArg::model);
    let settings = granpack::multistart::MultistartSettings {
        starts: args.starts,
        amplitude: args
            .amplitude
            .unwrap_or_else(|| granpack::multistart::default_amplitude(model)),
        seed: args.seed,
        cluster_tol: args.cluster_tol,
        equilibrium: granpack::equilibrium::EquilibriumSettings {
            model,
            solver: args.solver.map(cli::SolverArg::kind),
            tol: args.tol,
            ..Default::default()
        },
    };
    let report = granpack::multistart::run(&bed, &settings)?;
    granpack::io::write_atomic(&args.out, |w| {
        serde_json::to_writer_pretty(&mut *w, &report)?;
        w.write_all(b"\n")
    })?;
    println!(
        "{} starts ({} failed, {} not converged): {} distinct equilibria of the {} model",
        report.starts,
        report.failed,
        report.unconverged,
        report.equilibria.len(),
        model.name()
    );
    println!(
        "  k  starts  energy (J)        packing fraction  max residual  minimum  max |u|/r  max |x-x0|/r  median |f-f0|/f0  status"
    );
    for (k, e) in report.equilibria.iter().enumerate() {
        println!(
            "{k:>3}  {:>6}  {:<16.9e}  {:<16}  {:<12.3e}  {:<7}  {:<9.3e}  {:<12.3e}  {:<16}  {}",
            e.starts,
            e.energy,
            e.packing_fraction
                .map_or("n/a".into(), |p| format!("{p:.6}")),
            e.max_residual,
            e.minimum.map_or("?", |m| if m { "yes" } else { "no" }),
            e.max_displacement_over_r,
            e.distance_to_first_over_r,
            e.force_difference_to_first
                .map_or("n/a".into(), |d| format!("{d:.3e}")),
            e.status
        );
    }
    if let Some(prefix) = &args.beds {
        for (k, b) in report.beds.iter().enumerate() {
            let stem = format!("{}-{k}", prefix.display());
            granpack::io::write_bed(b, Path::new(&format!("{stem}.json")))?;
            granpack::io::write_bed(b, Path::new(&format!("{stem}.svg")))?;
        }
    }
    println!("wrote {}", display(&args.out));
    Ok(ExitCode::SUCCESS)
}
