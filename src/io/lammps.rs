//! LAMMPS export: a data file for `read_data` (`atom_style sphere`, 2D) and
//! an input deck that continues from the bed with granpack's own contact law.
//!
//! Both are pure writers over `&mut dyn Write`; [`super::write_bed`] writes
//! the pair `<stem>.data` + `<stem>.in` for either extension.
//!
//! How granpack's model maps onto LAMMPS (checked against the LAMMPS manual:
//! `read_data`, `set`, `pair_style gran/*`, `fix wall/gran`, `fix enforce2d`,
//! `Howto 2d`):
//!
//! * Units: `units si`, so lengths in m, masses in kg, forces in N, and the
//!   Hookean `Kn`, `Kt` of `pair_style gran/hooke/history` in N/m.
//! * Normal force: granpack `f_n = k_n * (R_i + R_j - d)`; the Hookean
//!   granular styles use `F = Kn * delta` with `delta = R_i + R_j - r`, no
//!   radius or thickness factor (that is the Hertzian style), also in 2D
//!   with sphere atoms. So `Kn = k_n`, unchanged.
//! * Walls: `fix wall/gran` uses `delta = radius - distance to the wall`,
//!   which is granpack's wall overlap `r - x`, `r - (W - x)`, `r - y`, with
//!   the same law and `Kn`. The floor is `yplane 0 NULL`, the sides
//!   `xplane 0 W`.
//! * Mass: `read_data` sets `mass = 4/3 pi r^3 density` even in 2D, which is
//!   granpack's `sphere` model. For the `disk` model (`pi r^2 rho`, per unit
//!   thickness) the data file lists the per-atom density `3 rho / (4 r)` so
//!   that `read_data` alone already gives `pi r^2 rho`, and the deck repeats
//!   it the LAMMPS way, `set group all density/disc rho`, and integrates with
//!   `fix nve/sphere disc` (moment of inertia of a disc).
//! * Friction: `Kt = k_t`, `xmu = mu`. LAMMPS data files carry no contact
//!   history, so tangential springs start at zero: only frictionless beds
//!   (`contact`, `rigid`, or any bed at `mu = 0`) start in equilibrium.

use std::io::Write;

use crate::bed::{Bed, MassModel, Model};

/// Restitution coefficient the deck's normal damping gives the lightest pair
/// of disks (heavier pairs are damped more: `gamma_n` is one global rate).
pub const RESTITUTION: f64 = 0.5;

/// Time steps per collision time of the lightest pair.
pub const STEPS_PER_COLLISION: f64 = 50.0;

/// Default length of the deck's `run` (override with `-var nsteps N`).
pub const DEFAULT_STEPS: u64 = 20_000;

/// Per-atom `density` column: what makes LAMMPS's `4/3 pi r^3 density` the
/// bed's mass (`rho` for `sphere`, `3 rho / (4 r)` for `disk`).
pub fn atom_density(bed: &Bed, r: f64) -> f64 {
    match bed.material.mass {
        MassModel::Sphere => bed.material.density,
        MassModel::Disk => 3.0 * bed.material.density / (4.0 * r),
    }
}

/// Simulation box `[xlo, xhi, ylo, yhi, zlo, zhi]`: the container's width,
/// from the floor to `2 dmax` above the highest disk top, and a z slab of
/// one largest diameter straddling 0.
pub fn box_bounds(bed: &Bed) -> [f64; 6] {
    let w = bed.container.width;
    let dmax = 2.0 * bed.rmax();
    let dz = if dmax > 0.0 { dmax } else { w };
    let top = bed.disks.iter().map(|d| d.y + d.r).fold(0.0, f64::max);
    [0.0, w, 0.0, top + 2.0 * dz, -0.5 * dz, 0.5 * dz]
}

fn mass_name(m: MassModel) -> &'static str {
    match m {
        MassModel::Sphere => "sphere",
        MassModel::Disk => "disk",
    }
}

fn model_note(model: Model) -> &'static str {
    match model {
        Model::Contact | Model::Rigid => {
            "frictionless contacts over all pairs: the same law as below, so the bed starts in equilibrium"
        }
        Model::Frictional => {
            "Coulomb friction on the stage-1 contacts: the normal forces carry over, the \
             tangential ones do not (no contact history in data files), so LAMMPS loads its \
             tangential springs with a small rearrangement"
        }
        Model::Bonded => {
            "two-sided springs (the paper's eq. 1): LAMMPS contacts are one-sided, so bonds in \
             tension are lost and the bed is not an equilibrium of this deck"
        }
        Model::None => "stage 1 only: tangent disks without overlaps, the bed will settle",
    }
}

/// Writes the data file (`read_data`, `atom_style sphere`, `dimension 2`).
///
/// Atom `k + 1` is disk `k` (placement order), all of type 1; `z = 0`.
pub fn write_data(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    let p = &bed.provenance;
    let [xlo, xhi, ylo, yhi, zlo, zhi] = box_bounds(bed);
    writeln!(
        w,
        "LAMMPS data file (atom_style sphere, 2d, units si) from granpack {} ({}), seed {}, model {}, mass {}",
        p.version,
        bed.schema,
        p.seed,
        bed.model.name(),
        mass_name(bed.material.mass)
    )?;
    writeln!(
        w,
        "# Read with: units si / dimension 2 / atom_style sphere / boundary f f p / read_data FILE"
    )?;
    writeln!(
        w,
        "# (the input deck written beside this file does all of it)."
    )?;
    writeln!(
        w,
        "# Container: floor y = 0, walls x = 0 and x = {xhi:?} m, open top; the box top is 2 dmax above the bed."
    )?;
    writeln!(
        w,
        "# Atoms: id type diameter density x y z; id = disk index + 1, z = 0."
    )?;
    match bed.material.mass {
        MassModel::Sphere => writeln!(
            w,
            "# density = {:?} kg/m^3: read_data sets mass = 4/3 pi r^3 density, granpack's sphere mass.",
            bed.material.density
        )?,
        MassModel::Disk => writeln!(
            w,
            "# density = 3 rho / (4 r), rho = {:?}: read_data's 4/3 pi r^3 density is then the disk mass pi r^2 rho \
             (per unit thickness); `set ... density/disc rho` gives the same.",
            bed.material.density
        )?,
    }
    writeln!(w)?;
    writeln!(w, "{} atoms", bed.disks.len())?;
    writeln!(w, "1 atom types")?;
    writeln!(w)?;
    writeln!(w, "{xlo:?} {xhi:?} xlo xhi")?;
    writeln!(w, "{ylo:?} {yhi:?} ylo yhi")?;
    writeln!(w, "{zlo:?} {zhi:?} zlo zhi")?;
    writeln!(w)?;
    if bed.disks.is_empty() {
        return Ok(());
    }
    writeln!(w, "Atoms # sphere")?;
    writeln!(w)?;
    for (k, d) in bed.disks.iter().enumerate() {
        writeln!(
            w,
            "{} 1 {:?} {:?} {:?} {:?} 0.0",
            k + 1,
            2.0 * d.r,
            atom_density(bed, d.r),
            d.x,
            d.y
        )?;
    }
    Ok(())
}

/// Time step of the deck: `t_c / 50`, `t_c = pi sqrt(m_eff / k_n)` the
/// collision time of the lightest pair (`m_eff = m_min / 2`).
pub fn timestep(bed: &Bed) -> f64 {
    let m_min = lightest(bed);
    std::f64::consts::PI * (0.5 * m_min / bed.material.k_n).sqrt() / STEPS_PER_COLLISION
}

/// Normal damping rate `gamma_n` (1/s) that gives the lightest pair the
/// restitution [`RESTITUTION`].
pub fn damping(bed: &Bed) -> f64 {
    let m_eff = 0.5 * lightest(bed);
    let ln_e = RESTITUTION.ln();
    let zeta = -ln_e / (std::f64::consts::PI.powi(2) + ln_e * ln_e).sqrt();
    // gran/hooke damping force m_eff gamma_n v_n = 2 zeta sqrt(k m_eff) v_n.
    2.0 * zeta * (bed.material.k_n / m_eff).sqrt()
}

fn lightest(bed: &Bed) -> f64 {
    let m = bed.disks.iter().map(|d| d.m).fold(f64::INFINITY, f64::min);
    if m.is_finite() {
        m
    } else {
        // An empty bed: any positive mass keeps the deck well-formed.
        bed.material
            .mass
            .mass(bed.container.width * 0.5, bed.material.density)
    }
}

/// Writes the input deck that reads `data_file` (a name relative to the
/// directory LAMMPS runs in, normally the deck's own) and runs the bed under
/// gravity with granpack's contact law. `lmp -in bed.in` runs it;
/// `-var nsteps N` changes the run length (`0`: forces at the start only).
///
/// The thermo output shows `c_fmax`, the largest `|net force| / (m g)` (the
/// equilibrium residual as granpack measures it), and `c_dmax`, the largest
/// displacement since the start (m).
pub fn write_input(bed: &Bed, data_file: &str, w: &mut dyn Write) -> std::io::Result<()> {
    let mat = &bed.material;
    let p = &bed.provenance;
    let width = bed.container.width;
    let rmin = bed.disks.iter().map(|d| d.r).fold(f64::INFINITY, f64::min);
    let rmin = if rmin.is_finite() { rmin } else { 0.5 * width };
    let g_scale = if mat.g > 0.0 { mat.g } else { 1.0 };
    let disc = mat.mass == MassModel::Disk;
    writeln!(
        w,
        "# LAMMPS input deck from granpack {} ({}), seed {}, model {}, {} disks.",
        p.version,
        bed.schema,
        p.seed,
        bed.model.name(),
        bed.disks.len()
    )?;
    writeln!(
        w,
        "# Run it in the directory that holds {data_file}: lmp -in THIS_FILE [-var nsteps N]"
    )?;
    writeln!(
        w,
        "# (nsteps 0: the forces at the start only; thermo c_fmax is then the equilibrium residual)."
    )?;
    writeln!(w, "# Bed model: {}.", model_note(bed.model))?;
    writeln!(w, "#")?;
    writeln!(w, "# granpack -> LAMMPS (units si: m, kg, s, N):")?;
    writeln!(
        w,
        "# * normal force: granpack f_n = k_n (R_i + R_j - d); gran/hooke/history's Hookean term is"
    )?;
    writeln!(
        w,
        "#   Kn * delta with the same delta and Kn in force/distance = N/m, with no radius or"
    )?;
    writeln!(
        w,
        "#   thickness factor (that is Hertz), in 2d too: Kn = k_n.  Tangential: Kt = k_t, xmu = mu."
    )?;
    writeln!(
        w,
        "# * walls: fix wall/gran uses delta = radius - distance to the wall, granpack's wall overlap"
    )?;
    writeln!(
        w,
        "#   (r - x, r - (W - x), r - y), with the same law and coefficients."
    )?;
    match mat.mass {
        MassModel::Sphere => {
            writeln!(
                w,
                "# * mass: sphere, 4/3 pi r^3 rho: what read_data gives atom_style sphere in 2d."
            )?;
            writeln!(w, "#   Moment of inertia of a sphere (fix nve/sphere).")?;
        }
        MassModel::Disk => {
            writeln!(
                w,
                "# * mass: disk, pi r^2 rho per unit thickness (masses and forces per metre; only"
            )?;
            writeln!(
                w,
                "#   m g / k_n enters the overlaps). read_data alone would give 4/3 pi r^3 density;"
            )?;
            writeln!(
                w,
                "#   the data file's density column is 3 rho / (4 r) so it already gives pi r^2 rho, and"
            )?;
            writeln!(
                w,
                "#   set density/disc below says so the LAMMPS way. fix nve/sphere disc: disc inertia."
            )?;
        }
    }
    writeln!(
        w,
        "# * damping: gamma_n gives the lightest pair restitution {RESTITUTION} (heavier pairs more);"
    )?;
    writeln!(
        w,
        "#   at rest it adds no force. gamma_t = gamma_n / 2 (NULL)."
    )?;
    writeln!(
        w,
        "# * time step: collision time of the lightest pair pi sqrt(m_min / (2 k_n)) / {STEPS_PER_COLLISION}."
    )?;
    writeln!(
        w,
        "# Note: the fix wall/gran manual says LAMMPS 28Mar23 to Jun26 put an extra contact-radius"
    )?;
    writeln!(
        w,
        "#   factor in gran/hooke tangential friction: irrelevant at mu = 0, check it for mu > 0."
    )?;
    writeln!(w)?;
    writeln!(
        w,
        "# index variables: `-var NAME VALUE` on the command line overrides any of them."
    )?;
    writeln!(w, "variable        nsteps index {DEFAULT_STEPS}")?;
    writeln!(w, "variable        kn     index {:?}", mat.k_n)?;
    writeln!(w, "variable        kt     index {:?}", mat.k_t)?;
    writeln!(w, "variable        mu     index {:?}", mat.mu)?;
    writeln!(w, "variable        g      index {:?}", mat.g)?;
    writeln!(w, "variable        gamman index {:?}", damping(bed))?;
    writeln!(w, "variable        dt     index {:?}", timestep(bed))?;
    writeln!(w, "variable        width  index {width:?}")?;
    writeln!(w)?;
    writeln!(w, "units           si")?;
    writeln!(w, "dimension       2")?;
    writeln!(w, "atom_style      sphere")?;
    writeln!(w, "boundary        f f p")?;
    writeln!(w, "newton          off")?;
    writeln!(w, "comm_modify     vel yes")?;
    if data_file.chars().any(char::is_whitespace) {
        writeln!(w, "read_data       \"{data_file}\"")?;
    } else {
        writeln!(w, "read_data       {data_file}")?;
    }
    if disc {
        writeln!(
            w,
            "set             group all density/disc {:?}",
            mat.density
        )?;
    }
    writeln!(w)?;
    writeln!(w, "neighbor        {:?} bin", 0.5 * rmin)?;
    writeln!(w, "neigh_modify    delay 0 every 1 check yes")?;
    writeln!(
        w,
        "pair_style      gran/hooke/history ${{kn}} ${{kt}} ${{gamman}} NULL ${{mu}} 1"
    )?;
    writeln!(w, "pair_coeff      * *")?;
    writeln!(w, "timestep        ${{dt}}")?;
    writeln!(w)?;
    writeln!(
        w,
        "fix             integrate all nve/sphere{}",
        if disc { " disc" } else { "" }
    )?;
    writeln!(
        w,
        "fix             gravity all gravity ${{g}} vector 0 -1 0"
    )?;
    writeln!(
        w,
        "fix             floor all wall/gran hooke/history ${{kn}} ${{kt}} ${{gamman}} NULL ${{mu}} 1 yplane 0.0 NULL"
    )?;
    writeln!(
        w,
        "fix             sides all wall/gran hooke/history ${{kn}} ${{kt}} ${{gamman}} NULL ${{mu}} 1 xplane 0.0 ${{width}}"
    )?;
    writeln!(w, "fix             plane all enforce2d")?;
    writeln!(w)?;
    writeln!(
        w,
        "# c_fmax: max |net force| / (m g) (granpack's residual); c_dmax: max displacement (m)."
    )?;
    writeln!(w, "compute         disp all displace/atom")?;
    writeln!(
        w,
        "variable        fres atom sqrt(fx*fx+fy*fy)/(mass*{g_scale:?})"
    )?;
    writeln!(w, "variable        dres atom c_disp[4]")?;
    writeln!(w, "compute         fmax all reduce max v_fres")?;
    writeln!(w, "compute         dmax all reduce max v_dres")?;
    writeln!(w, "thermo_style    custom step atoms ke c_fmax c_dmax")?;
    writeln!(w, "thermo_modify   format float %.9e")?;
    writeln!(w, "thermo          1000")?;
    writeln!(w, "run             ${{nsteps}}")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bed::{Disk, Material, Metrics, Provenance, SCHEMA, Support};
    use crate::container::{Container, Wall};

    fn bed(mass: MassModel, radii: &[f64]) -> Bed {
        let material = Material {
            mass,
            ..Material::default()
        };
        Bed {
            schema: SCHEMA.into(),
            provenance: Provenance::default(),
            container: Container { width: 0.01 },
            material,
            model: Model::Contact,
            disks: radii
                .iter()
                .enumerate()
                .map(|(k, &r)| Disk {
                    x: 0.001 + 0.002 * k as f64,
                    y: r,
                    r,
                    m: mass.mass(r, material.density),
                    supports: [Support::Wall(Wall::Bottom); 2],
                    theta: None,
                })
                .collect(),
            contacts: Vec::new(),
            wall_contacts: Vec::new(),
            metrics: Metrics::default(),
        }
    }

    #[test]
    fn density_column_gives_the_bed_mass_in_both_models() {
        for mass in [MassModel::Sphere, MassModel::Disk] {
            let b = bed(mass, &[1e-4, 7e-4]);
            for d in &b.disks {
                let lammps = 4.0 / 3.0 * std::f64::consts::PI * d.r.powi(3) * atom_density(&b, d.r);
                assert!((lammps / d.m - 1.0).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn damping_gives_the_lightest_pair_its_restitution() {
        let b = bed(MassModel::Sphere, &[1e-4, 5e-4]);
        let m_eff = 0.5 * b.disks[0].m;
        let k = b.material.k_n;
        // Damped oscillator m x'' + m gamma x' + k x = 0: e = exp(-zeta pi / sqrt(1 - zeta^2)).
        let zeta = damping(&b) * m_eff / (2.0 * (k * m_eff).sqrt());
        let e = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        assert!((e - RESTITUTION).abs() < 1e-12, "e = {e}");
        let t_c = std::f64::consts::PI * (m_eff / k).sqrt();
        assert!((timestep(&b) * STEPS_PER_COLLISION / t_c - 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_empty_bed_still_writes_a_header_and_deck() {
        let b = bed(MassModel::Sphere, &[]);
        let mut data = Vec::new();
        write_data(&b, &mut data).unwrap();
        let data = String::from_utf8(data).unwrap();
        assert!(data.contains("\n0 atoms\n") && !data.contains("Atoms #"));
        let mut deck = Vec::new();
        write_input(&b, "bed.data", &mut deck).unwrap();
        let deck = String::from_utf8(deck).unwrap();
        assert!(!deck.contains("inf") && !deck.contains("NaN"));
    }
}
