//! DEM exports: LAMMPS data file + input deck, VTK (legacy and XML), YADE text.
//!
//! Well-formedness: counts, header fields, numbers that parse back to the
//! bed's own values. LAMMPS itself (Debian's `lammps`, binary `lmp` or
//! `lmp_serial`): `read_data` reads every atom, and beds in exact
//! equilibrium (closed forms: a disk on the floor, a column of disks, two
//! disks against the walls carrying a third) start with net forces
//! <= 1e-6 m g and move <= 1e-6 of the mean radius in 2000 steps, which
//! checks units, the stiffness mapping, masses, walls and gravity at once.
//! A generated `contact` bed (mu = 0) gets the same check. Without LAMMPS
//! these tests fail when `CI` is set and say so otherwise.

use std::path::{Path, PathBuf};
use std::process::Command;

use granpack::bed::{MassModel, Metrics, Provenance, SCHEMA};
use granpack::io::{self, Format, lammps, vtk};
use granpack::pipeline::{GenerateSettings, stage1};
use granpack::sizes::DistKind;
use granpack::{Bed, Contact, Container, Disk, Material, Model, Support, Wall, WallContact};

// ---------------------------------------------------------------- helpers

#[path = "common/scratch.rs"]
mod scratch;

fn tempdir(name: &str) -> scratch::Scratch {
    scratch::Scratch::new("exports", name)
}

fn render(f: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>) -> String {
    let mut buf = Vec::new();
    f(&mut buf).unwrap();
    String::from_utf8(buf).unwrap()
}

fn num(s: &str) -> f64 {
    s.parse::<f64>()
        .unwrap_or_else(|e| panic!("{s:?} is not a number: {e}"))
}

/// A small seeded stage-1 bed (mm grains), relaxed with nothing.
fn small_bed(mass: MassModel) -> Bed {
    let mut s = GenerateSettings {
        seed: 7,
        ..Default::default()
    };
    s.packing.n = Some(40);
    s.sizes.dist = DistKind::Uniform;
    s.sizes.rmin = Some(0.5e-3);
    s.sizes.rmax = Some(1.0e-3);
    s.material.mass = mass;
    s.equilibrium.model = Model::None;
    let mut bed = stage1(&s).unwrap();
    // Give the contacts forces and a rotation so every array is non-trivial.
    for (k, c) in bed.contacts.iter_mut().enumerate() {
        c.force = 1e-4 * (k + 1) as f64;
        c.overlap = c.force / bed.material.k_n;
    }
    for c in &mut bed.wall_contacts {
        c.force = 2e-4;
        c.overlap = 2e-8;
    }
    bed.disks[3].theta = Some(0.25);
    bed
}

fn material(mass: MassModel, mu: f64) -> Material {
    Material {
        mu,
        mass,
        ..Material::default()
    }
}

fn hand_bed(width: f64, mat: Material, disks: Vec<Disk>) -> Bed {
    Bed {
        schema: SCHEMA.into(),
        provenance: Provenance {
            version: env!("CARGO_PKG_VERSION").into(),
            command: "hand-made".into(),
            seed: 0,
            settings: None,
        },
        container: Container { width },
        material: mat,
        model: Model::Contact,
        disks,
        contacts: Vec::new(),
        wall_contacts: Vec::new(),
        metrics: Metrics::default(),
    }
}

fn disk(x: f64, y: f64, r: f64, m: f64, supports: [Support; 2]) -> Disk {
    Disk {
        x,
        y,
        r,
        m,
        supports,
        theta: None,
    }
}

const FLOOR: [Support; 2] = [Support::Wall(Wall::Bottom), Support::Wall(Wall::Bottom)];

/// One disk of radius `r` resting on the floor: overlap `m g / k_n`.
fn single_disk(mass: MassModel, r: f64) -> Bed {
    let mat = material(mass, 0.0);
    let m = mass.mass(r, mat.density);
    let delta = m * mat.g / mat.k_n;
    let mut bed = hand_bed(4.0 * r, mat, vec![disk(2.0 * r, r - delta, r, m, FLOOR)]);
    bed.wall_contacts.push(WallContact {
        i: 0,
        wall: Wall::Bottom,
        overlap: delta,
        force: m * mat.g,
        tangential: 0.0,
    });
    bed
}

/// `n` equal disks stacked in a box one diameter wide: the contact below
/// disk `k` (from the bottom) carries `(n - k) m g`, overlap `(n - k) m g / k_n`.
fn column(n: usize, r: f64) -> Bed {
    let mat = material(MassModel::Sphere, 0.0);
    let m = MassModel::Sphere.mass(r, mat.density);
    let w = m * mat.g;
    let mut bed = hand_bed(2.0 * r, mat, Vec::new());
    let mut y = r - n as f64 * w / mat.k_n;
    for k in 0..n {
        let load = (n - k) as f64 * w;
        if k > 0 {
            y += 2.0 * r - load / mat.k_n;
            bed.contacts.push(Contact {
                i: k - 1,
                j: k,
                overlap: load / mat.k_n,
                force: load,
                tangential: 0.0,
            });
        }
        let supports = if k == 0 {
            FLOOR
        } else {
            [Support::Disk(k - 1), Support::Disk(k - 1)]
        };
        bed.disks.push(disk(r, y, r, m, supports));
    }
    bed.wall_contacts.push(WallContact {
        i: 0,
        wall: Wall::Bottom,
        overlap: n as f64 * w / mat.k_n,
        force: n as f64 * w,
        tangential: 0.0,
    });
    bed
}

/// Two disks of radius `rb` on the floor, each against a side wall, and a
/// disk of radius `rt` resting on both: oblique contacts, side walls loaded,
/// two masses. Solved by fixed-point iteration on the overlaps (the geometry
/// moves by ~1e-5 of a radius, so it converges to round-off in a few steps).
fn arch(mass: MassModel) -> Bed {
    let (rb, rt, width) = (1.0e-3, 0.8e-3, 4.6e-3);
    let mat = material(mass, 0.0);
    let (mb, mt) = (mass.mass(rb, mat.density), mass.mass(rt, mat.density));
    let (k, g) = (mat.k_n, mat.g);
    let (mut dw, mut df, mut dc) = (0.0, 0.0, 0.0);
    let geometry = |dw: f64, df: f64, dc: f64| {
        let (xl, yl) = (rb - dw, rb - df);
        let dx = 0.5 * width - xl;
        let d = rb + rt - dc;
        let dy = (d * d - dx * dx).sqrt();
        (xl, yl, dx / d, dy / d, yl + dy)
    };
    for _ in 0..100 {
        let (_, _, nx, ny, _) = geometry(dw, df, dc);
        dc = mt * g / (2.0 * k * ny);
        dw = dc * nx;
        df = (mb * g + k * dc * ny) / k;
    }
    let (xl, yl, _, _, yt) = geometry(dw, df, dc);
    let mut bed = hand_bed(
        width,
        mat,
        vec![
            disk(
                xl,
                yl,
                rb,
                mb,
                [Support::Wall(Wall::Left), Support::Wall(Wall::Bottom)],
            ),
            disk(
                width - xl,
                yl,
                rb,
                mb,
                [Support::Wall(Wall::Bottom), Support::Wall(Wall::Right)],
            ),
            disk(
                0.5 * width,
                yt,
                rt,
                mt,
                [Support::Disk(0), Support::Disk(1)],
            ),
        ],
    );
    for i in [0, 1] {
        bed.contacts.push(Contact {
            i,
            j: 2,
            overlap: dc,
            force: k * dc,
            tangential: 0.0,
        });
        bed.wall_contacts.push(WallContact {
            i,
            wall: Wall::Bottom,
            overlap: df,
            force: k * df,
            tangential: 0.0,
        });
        bed.wall_contacts.push(WallContact {
            i,
            wall: if i == 0 { Wall::Left } else { Wall::Right },
            overlap: dw,
            force: k * dw,
            tangential: 0.0,
        });
    }
    bed
}

/// The closed forms are equilibria by granpack's own measure, before LAMMPS sees them.
#[test]
fn hand_made_beds_are_equilibria() {
    for bed in [
        single_disk(MassModel::Sphere, 1e-3),
        single_disk(MassModel::Disk, 1e-3),
        column(6, 1e-3),
        arch(MassModel::Sphere),
        arch(MassModel::Disk),
    ] {
        bed.validate().unwrap();
        let res = granpack::balance::residuals(&bed).max();
        assert!(res < 1e-12, "residual {res}");
        // The listed overlaps are the geometric ones.
        for c in &bed.contacts {
            let (a, b) = (&bed.disks[c.i], &bed.disks[c.j]);
            let geo = a.r + b.r - (a.x - b.x).hypot(a.y - b.y);
            assert!(
                (geo - c.overlap).abs() < 1e-9 * c.overlap,
                "{geo} vs {}",
                c.overlap
            );
        }
        for c in &bed.wall_contacts {
            let d = &bed.disks[c.i];
            let geo = bed.container.wall_overlap(c.wall, d.x, d.y, d.r);
            assert!(
                (geo - c.overlap).abs() < 1e-9 * c.overlap,
                "{geo} vs {}",
                c.overlap
            );
        }
    }
}

// ------------------------------------------------------- LAMMPS data file

struct DataFile {
    title: String,
    atoms: usize,
    types: usize,
    bounds: [f64; 6],
    /// id, type, diameter, density, x, y, z
    rows: Vec<(usize, usize, [f64; 5])>,
}

fn parse_data(text: &str) -> DataFile {
    let mut lines = text.lines();
    let title = lines.next().unwrap().to_string();
    let (mut atoms, mut types) = (None, None);
    let mut bounds = [f64::NAN; 6];
    let mut rows = Vec::new();
    let mut in_atoms = false;
    for line in lines {
        let body = line.split('#').next().unwrap().trim();
        if line.trim_start().starts_with("Atoms") {
            assert_eq!(line.trim(), "Atoms # sphere");
            in_atoms = true;
            continue;
        }
        if body.is_empty() {
            continue;
        }
        let f: Vec<&str> = body.split_whitespace().collect();
        if in_atoms {
            assert_eq!(f.len(), 7, "atom line {line:?}");
            rows.push((
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                [num(f[2]), num(f[3]), num(f[4]), num(f[5]), num(f[6])],
            ));
        } else if f.len() == 2 && f[1] == "atoms" {
            atoms = Some(f[0].parse().unwrap());
        } else if f.len() == 3 && f[1] == "atom" && f[2] == "types" {
            types = Some(f[0].parse().unwrap());
        } else if f.len() == 4 {
            let at = match (f[2], f[3]) {
                ("xlo", "xhi") => 0,
                ("ylo", "yhi") => 2,
                ("zlo", "zhi") => 4,
                _ => panic!("unexpected header line {line:?}"),
            };
            bounds[at] = num(f[0]);
            bounds[at + 1] = num(f[1]);
        } else {
            panic!("unexpected header line {line:?}");
        }
    }
    DataFile {
        title,
        atoms: atoms.expect("atoms line"),
        types: types.expect("atom types line"),
        bounds,
        rows,
    }
}

#[test]
fn lammps_data_file_is_well_formed_and_exact() {
    for mass in [MassModel::Sphere, MassModel::Disk] {
        let bed = small_bed(mass);
        let text = render(|w| lammps::write_data(&bed, w));
        let f = parse_data(&text);
        assert!(f.title.starts_with("LAMMPS data file"));
        assert!(
            f.title
                .contains(&format!("granpack {}", env!("CARGO_PKG_VERSION")))
        );
        assert!(f.title.contains("seed 7"), "{}", f.title);
        assert!(f.title.contains("model none"), "{}", f.title);
        assert_eq!(f.atoms, bed.disks.len());
        assert_eq!(f.types, 1);
        assert_eq!(f.rows.len(), bed.disks.len());
        let dmax = 2.0 * bed.rmax();
        let top = bed.disks.iter().map(|d| d.y + d.r).fold(0.0, f64::max);
        assert_eq!(f.bounds[0], 0.0);
        assert_eq!(f.bounds[1], bed.container.width);
        assert_eq!(f.bounds[2], 0.0);
        assert!(f.bounds[3] > top + dmax, "box top above the bed");
        assert_eq!(f.bounds[4], -0.5 * dmax);
        assert_eq!(f.bounds[5], 0.5 * dmax);
        for (k, (id, ty, v)) in f.rows.iter().enumerate() {
            let d = &bed.disks[k];
            assert_eq!((*id, *ty), (k + 1, 1));
            // Bit-exact positions and radii: overlaps are ~1e-5 r.
            assert_eq!(v[0], 2.0 * d.r);
            assert_eq!(v[2], d.x);
            assert_eq!(v[3], d.y);
            assert_eq!(v[4], 0.0);
            // LAMMPS's mass from the density column is the bed's mass.
            let lmp_mass = 4.0 * std::f64::consts::PI / 3.0 * (0.5 * v[0]).powi(3) * v[1];
            assert!(
                (lmp_mass / d.m - 1.0).abs() < 1e-14,
                "mass {lmp_mass} vs {}",
                d.m
            );
            if mass == MassModel::Sphere {
                assert_eq!(v[1], bed.material.density);
            }
        }
    }
}

#[test]
fn lammps_deck_is_well_formed() {
    for mass in [MassModel::Sphere, MassModel::Disk] {
        let bed = small_bed(mass);
        let text = render(|w| lammps::write_input(&bed, "my bed.data", w));
        let var = |name: &str| -> f64 {
            let line = text
                .lines()
                .find(|l| {
                    let f: Vec<_> = l.split_whitespace().collect();
                    f.len() == 4 && f[0] == "variable" && f[1] == name && f[2] == "index"
                })
                .unwrap_or_else(|| panic!("no variable {name}"));
            num(line.split_whitespace().nth(3).unwrap())
        };
        let m = &bed.material;
        assert_eq!(var("kn"), m.k_n);
        assert_eq!(var("kt"), m.k_t);
        assert_eq!(var("mu"), m.mu);
        assert_eq!(var("g"), m.g);
        assert_eq!(var("width"), bed.container.width);
        assert_eq!(var("nsteps"), lammps::DEFAULT_STEPS as f64);
        assert_eq!(var("dt"), lammps::timestep(&bed));
        assert!(var("dt") > 0.0 && var("gamman") > 0.0);
        for needle in [
            "units           si",
            "dimension       2",
            "atom_style      sphere",
            "boundary        f f p",
            "read_data       \"my bed.data\"",
            "pair_style      gran/hooke/history ${kn} ${kt} ${gamman} NULL ${mu} 1",
            "yplane 0.0 NULL",
            "xplane 0.0 ${width}",
            "fix             gravity all gravity ${g} vector 0 -1 0",
            "run             ${nsteps}",
        ] {
            assert!(text.contains(needle), "deck lacks {needle:?}");
        }
        // enforce2d is the last fix, so it zeroes what the others add.
        let fixes: Vec<_> = text.lines().filter(|l| l.starts_with("fix ")).collect();
        assert!(fixes.last().unwrap().contains("enforce2d"));
        let disc = mass == MassModel::Disk;
        assert_eq!(text.contains("density/disc"), disc);
        assert_eq!(text.contains("nve/sphere disc"), disc);
    }
}

// ------------------------------------------------------------------- VTK

/// Sections of a legacy VTK file: keyword line -> following value lines.
fn parse_legacy(text: &str) -> (Vec<String>, Vec<(String, Vec<String>)>) {
    let lines: Vec<&str> = text.lines().collect();
    let header = lines[..4].iter().map(|s| s.to_string()).collect();
    let mut sections: Vec<(String, Vec<String>)> = Vec::new();
    for l in &lines[4..] {
        let first = l.split_whitespace().next().unwrap_or("");
        let is_keyword = first.chars().next().is_some_and(|c| c.is_ascii_uppercase());
        if is_keyword {
            sections.push((l.to_string(), Vec::new()));
        } else {
            sections.last_mut().unwrap().1.push(l.to_string());
        }
    }
    (header, sections)
}

fn expected_sums(bed: &Bed) -> (Vec<f64>, Vec<f64>) {
    let n = bed.disks.len();
    let (mut o, mut f) = (vec![0.0; n], vec![0.0; n]);
    for c in &bed.contacts {
        for k in [c.i, c.j] {
            o[k] += c.overlap.max(0.0);
            f[k] += c.force.abs();
        }
    }
    for c in &bed.wall_contacts {
        o[c.i] += c.overlap.max(0.0);
        f[c.i] += c.force.abs();
    }
    (o, f)
}

#[test]
fn legacy_vtk_is_well_formed() {
    let bed = small_bed(MassModel::Sphere);
    let (n, m) = (bed.disks.len(), bed.contacts.len());
    assert!(m > 0);
    let text = render(|w| vtk::write_legacy(&bed, w));
    let (header, sections) = parse_legacy(&text);
    assert_eq!(header[0], "# vtk DataFile Version 3.0");
    assert!(header[1].contains("seed 7") && header[1].len() < 256);
    assert_eq!(header[2], "ASCII");
    assert_eq!(header[3], "DATASET POLYDATA");
    let find = |key: &str| {
        sections
            .iter()
            .find(|(k, _)| k == key)
            .unwrap_or_else(|| {
                panic!(
                    "no section {key:?} in {:?}",
                    sections.iter().map(|s| &s.0).collect::<Vec<_>>()
                )
            })
            .1
            .clone()
    };
    let pts = find(&format!("POINTS {n} double"));
    assert_eq!(pts.len(), n);
    for (p, d) in pts.iter().zip(&bed.disks) {
        let v: Vec<f64> = p.split_whitespace().map(num).collect();
        assert_eq!(v, vec![d.x, d.y, 0.0]);
    }
    let verts = find(&format!("VERTICES {n} {}", 2 * n));
    assert!(
        verts
            .iter()
            .enumerate()
            .all(|(k, l)| *l == format!("1 {k}"))
    );
    let lines = find(&format!("LINES {m} {}", 3 * m));
    for (l, c) in lines.iter().zip(&bed.contacts) {
        assert_eq!(*l, format!("2 {} {}", c.i, c.j));
    }
    assert_eq!(lines.len(), m);
    assert!(find(&format!("POINT_DATA {n}")).is_empty());
    assert!(find(&format!("CELL_DATA {}", n + m)).is_empty());
    // Each scalar array: LOOKUP_TABLE line, then one value per point / cell.
    let array = |name: &str| -> Vec<f64> {
        let body = find(&format!("SCALARS {name} double 1"));
        let idx = sections
            .iter()
            .position(|(k, _)| *k == format!("SCALARS {name} double 1"))
            .unwrap();
        assert!(body.is_empty());
        assert_eq!(sections[idx + 1].0, "LOOKUP_TABLE default");
        sections[idx + 1].1.iter().map(|s| num(s)).collect()
    };
    let (o, f) = expected_sums(&bed);
    assert_eq!(
        array("radius"),
        bed.disks.iter().map(|d| d.r).collect::<Vec<_>>()
    );
    assert_eq!(
        array("mass"),
        bed.disks.iter().map(|d| d.m).collect::<Vec<_>>()
    );
    assert_eq!(array("overlap_sum"), o);
    assert_eq!(array("force_sum"), f);
    let rot = array("rotation");
    assert_eq!(rot.len(), n);
    assert_eq!(rot[3], 0.25);
    assert_eq!(rot.iter().filter(|&&t| t != 0.0).count(), 1);
    let force = array("force");
    assert_eq!(force.len(), n + m);
    assert!(force[..n].iter().all(|&v| v == 0.0));
    assert_eq!(
        force[n..],
        bed.contacts.iter().map(|c| c.force).collect::<Vec<_>>()[..]
    );
    assert_eq!(array("overlap").len(), n + m);
}

/// Text between `<tag ...>` and `</tag>` for every DataArray, with its attributes.
fn xml_arrays(text: &str) -> Vec<(String, Vec<String>)> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(start) = rest.find("<DataArray") {
        let open_end = start + rest[start..].find('>').unwrap();
        let attrs = rest[start..open_end].to_string();
        let close = open_end + rest[open_end..].find("</DataArray>").unwrap();
        let values = rest[open_end + 1..close]
            .split_whitespace()
            .map(str::to_string)
            .collect();
        out.push((attrs, values));
        rest = &rest[close..];
    }
    out
}

#[test]
fn xml_vtu_is_well_formed() {
    let bed = small_bed(MassModel::Disk);
    let (n, m) = (bed.disks.len(), bed.contacts.len());
    let text = render(|w| vtk::write_xml(&bed, w));
    assert!(text.starts_with("<?xml version=\"1.0\"?>"));
    assert!(text.contains("<VTKFile type=\"UnstructuredGrid\""));
    assert!(text.contains(&format!(
        "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{}\">",
        n + m
    )));
    assert!(text.trim_end().ends_with("</VTKFile>"));
    // Balanced tags.
    for tag in [
        "VTKFile",
        "UnstructuredGrid",
        "Piece",
        "PointData",
        "CellData",
        "Points",
        "Cells",
    ] {
        assert_eq!(
            text.matches(&format!("<{tag}")).count(),
            text.matches(&format!("</{tag}>")).count(),
            "{tag}"
        );
    }
    let arrays = xml_arrays(&text);
    let get = |name: &str| {
        arrays
            .iter()
            .find(|(a, _)| a.contains(&format!("Name=\"{name}\"")))
            .unwrap_or_else(|| panic!("no array {name}"))
            .1
            .clone()
    };
    let (o, f) = expected_sums(&bed);
    let nums = |v: Vec<String>| v.iter().map(|s| num(s)).collect::<Vec<_>>();
    assert_eq!(
        nums(get("radius")),
        bed.disks.iter().map(|d| d.r).collect::<Vec<_>>()
    );
    assert_eq!(nums(get("overlap_sum")), o);
    assert_eq!(nums(get("force_sum")), f);
    assert_eq!(get("rotation").len(), n);
    assert_eq!(get("force").len(), n + m);
    assert_eq!(get("overlap").len(), n + m);
    let points = arrays
        .iter()
        .find(|(a, _)| a.contains("NumberOfComponents=\"3\""))
        .unwrap();
    assert_eq!(points.1.len(), 3 * n);
    let conn: Vec<usize> = get("connectivity")
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
    let offsets: Vec<usize> = get("offsets").iter().map(|s| s.parse().unwrap()).collect();
    let types: Vec<u8> = get("types").iter().map(|s| s.parse().unwrap()).collect();
    assert_eq!(offsets.len(), n + m);
    assert_eq!(types.len(), n + m);
    assert_eq!(*offsets.last().unwrap(), conn.len());
    assert_eq!(conn.len(), n + 2 * m);
    assert!(conn.iter().all(|&p| p < n));
    assert!(types[..n].iter().all(|&t| t == 1) && types[n..].iter().all(|&t| t == 3));
    for (c, ct) in bed.contacts.iter().enumerate() {
        let end = offsets[n + c];
        assert_eq!(&conn[end - 2..end], &[ct.i, ct.j]);
    }
}

#[test]
fn yade_text_is_well_formed() {
    let bed = small_bed(MassModel::Sphere);
    let text = render(|w| granpack::io::yade::write(&bed, w));
    let mut rows = Vec::new();
    for line in text.lines() {
        assert!(
            !line.trim().is_empty(),
            "ymport.text cannot skip blank lines"
        );
        if line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line.split_whitespace().map(num).collect();
        assert_eq!(v.len(), 4, "{line:?}");
        rows.push(v);
    }
    assert_eq!(rows.len(), bed.disks.len());
    for (v, d) in rows.iter().zip(&bed.disks) {
        assert_eq!(v, &vec![d.x, d.y, 0.0, d.r]);
    }
    assert!(text.lines().next().unwrap().contains("seed 7"));
}

#[test]
fn out_extensions_choose_the_format_and_write_the_lammps_pair() {
    let bed = small_bed(MassModel::Sphere);
    let dir = tempdir("dispatch");
    for (ext, fmt) in [
        ("data", Format::LammpsData),
        ("in", Format::LammpsInput),
        ("vtk", Format::Vtk),
        ("VTU", Format::Vtu),
        ("yade", Format::Yade),
    ] {
        let p = dir.join(format!("b-{ext}.{ext}"));
        assert_eq!(Format::from_path(&p).unwrap(), fmt);
        io::write_bed(&bed, &p).unwrap();
        assert!(p.exists());
    }
    // Either LAMMPS extension writes both files, the deck naming the data file.
    for stem in ["b-data", "b-in"] {
        let data = std::fs::read_to_string(dir.join(format!("{stem}.data"))).unwrap();
        let deck = std::fs::read_to_string(dir.join(format!("{stem}.in"))).unwrap();
        assert_eq!(parse_data(&data).atoms, bed.disks.len());
        assert!(deck.contains(&format!("read_data       {stem}.data\n")));
    }
    let err = Format::from_path(Path::new("bed.xyz"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bed.xyz") && err.contains(".data") && err.contains(".vtk"),
        "{err}"
    );
    // No temporary files left behind.
    for e in std::fs::read_dir(&dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.ends_with(".tmp"), "{name}");
    }
}

// ---------------------------------------------------------------- LAMMPS

/// The LAMMPS binary, or `None` (then the caller returns). With `CI` set a
/// missing LAMMPS is a failure, not a skip.
fn lammps() -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["lmp", "lmp_serial"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    if std::env::var_os("CI").is_some() {
        panic!(
            "LAMMPS (lmp or lmp_serial) is not on PATH; CI must install it (apt-get install lammps)"
        );
    }
    eprintln!(
        "NOTE: LAMMPS (lmp or lmp_serial) is not on PATH: this LAMMPS check did not run \
         (apt-get install lammps; with CI set it fails instead)"
    );
    None
}

/// Thermo rows of a LAMMPS run: column name -> value, one map per row.
struct Run {
    stdout: String,
    rows: Vec<Vec<(String, f64)>>,
}

impl Run {
    fn get(&self, row: usize, col: &str) -> f64 {
        self.rows[row]
            .iter()
            .find(|(k, _)| k == col)
            .unwrap_or_else(|| panic!("no thermo column {col}"))
            .1
    }
    fn last(&self, col: &str) -> f64 {
        self.get(self.rows.len() - 1, col)
    }
}

/// Writes `bed` as `<dir>/bed.data` + `bed.in` through `write_bed` and runs
/// the deck as shipped, with `-var nsteps steps`.
fn run_lammps(lmp: &Path, bed: &Bed, name: &str, steps: u64) -> Run {
    let dir = tempdir(name);
    io::write_bed(bed, &dir.join("bed.data")).unwrap();
    let out = Command::new(lmp)
        .current_dir(&dir)
        .args(["-in", "bed.in", "-var", "nsteps", &steps.to_string()])
        .args(["-log", "none", "-nocite"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success() && !stdout.contains("ERROR"),
        "lmp failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!stdout.contains("WARNING"), "LAMMPS warned:\n{stdout}");
    let mut rows = Vec::new();
    let mut header: Option<Vec<String>> = None;
    for line in stdout.lines() {
        if line.trim_start().starts_with("Step ") {
            header = Some(line.split_whitespace().map(str::to_string).collect());
            continue;
        }
        if line.starts_with("Loop time") {
            header = None;
        }
        if let Some(h) = &header {
            let v: Vec<f64> = line.split_whitespace().map(num).collect();
            assert_eq!(v.len(), h.len(), "thermo row {line:?}");
            rows.push(h.iter().cloned().zip(v).collect());
        }
    }
    assert!(!rows.is_empty(), "no thermo output:\n{stdout}");
    Run { stdout, rows }
}

fn mean_radius(bed: &Bed) -> f64 {
    bed.disks.iter().map(|d| d.r).sum::<f64>() / bed.disks.len() as f64
}

/// The check: initial max net force <= 1e-6 m g and max displacement
/// after 2000 steps <= 1e-6 of the mean radius. Returns both ratios.
fn assert_stays_put(lmp: &Path, bed: &Bed, name: &str) -> (f64, f64) {
    let start = run_lammps(lmp, bed, name, 0);
    let fmax = start.get(0, "c_fmax");
    assert_eq!(start.get(0, "Atoms") as usize, bed.disks.len());
    let run = run_lammps(lmp, bed, name, 2000);
    assert_eq!(run.last("Step"), 2000.0);
    assert_eq!(run.last("Atoms") as usize, bed.disks.len(), "atoms lost");
    let disp = run.last("c_dmax") / mean_radius(bed);
    eprintln!("{name}: initial max |F| / m g = {fmax:.3e}, max displacement / mean r = {disp:.3e}");
    assert!(
        fmax <= 1e-6,
        "{name}: initial max |F| / m g = {fmax:e}\n{}",
        start.stdout
    );
    assert!(disp <= 1e-6, "{name}: max displacement / mean r = {disp:e}");
    (fmax, disp)
}

#[test]
fn lammps_reads_the_data_file_with_every_atom() {
    let Some(lmp) = lammps() else { return };
    for mass in [MassModel::Sphere, MassModel::Disk] {
        let bed = small_bed(mass);
        let run = run_lammps(&lmp, &bed, "read", 0);
        let n = bed.disks.len();
        assert!(
            run.stdout.contains(&format!("  {n} atoms\n")),
            "read_data did not report {n} atoms:\n{}",
            run.stdout
        );
        assert_eq!(run.get(0, "Atoms") as usize, n);
        assert_eq!(run.get(0, "Step"), 0.0);
    }
}

#[test]
fn lammps_holds_a_disk_on_the_floor() {
    let Some(lmp) = lammps() else { return };
    for mass in [MassModel::Sphere, MassModel::Disk] {
        assert_stays_put(&lmp, &single_disk(mass, 1e-3), &format!("single-{mass:?}"));
    }
    // Control: the same disk merely touching the floor (no overlap) is not
    // held up; the check sees the whole weight and the fall.
    let mut bed = single_disk(MassModel::Sphere, 1e-3);
    bed.disks[0].y = bed.disks[0].r;
    let start = run_lammps(&lmp, &bed, "single-touching", 0);
    assert!((start.get(0, "c_fmax") - 1.0).abs() < 1e-9);
    let run = run_lammps(&lmp, &bed, "single-touching", 2000);
    assert!(run.last("c_dmax") / bed.disks[0].r > 1e-5);
}

#[test]
fn lammps_holds_a_column_in_a_box_one_diameter_wide() {
    let Some(lmp) = lammps() else { return };
    assert_stays_put(&lmp, &column(8, 1e-3), "column");
    // Control: halving every overlap (a k_n off by 2) is caught.
    let mut bed = column(8, 1e-3);
    bed.material.k_n *= 2.0;
    let start = run_lammps(&lmp, &bed, "column-stiff", 0);
    assert!(start.get(0, "c_fmax") > 0.1);
}

#[test]
fn lammps_holds_two_disks_against_the_walls_carrying_a_third() {
    let Some(lmp) = lammps() else { return };
    for mass in [MassModel::Sphere, MassModel::Disk] {
        assert_stays_put(&lmp, &arch(mass), &format!("arch-{mass:?}"));
    }
    // Control: with the right wall moved out of reach, the right bottom disk
    // loses its side support (net force ~0.27 m g).
    let mut bed = arch(MassModel::Sphere);
    bed.container.width += 1e-6;
    let start = run_lammps(&lmp, &bed, "arch-no-walls", 0);
    assert!(start.get(0, "c_fmax") > 0.1, "{}", start.get(0, "c_fmax"));
}

/// The check on a generated bed: a `contact`-model bed (frictionless
/// soft disks, stage 2) exported with mu = 0 stays put under LAMMPS.
/// mm grains: LAMMPS works on absolute coordinates in doubles, so its force
/// noise is ~k_n ulp(y); for 40 um grains high in a cm bed that alone is
/// ~2e-6 m g, above the 1e-6 bound, whatever granpack writes.
#[test]
fn lammps_holds_a_generated_contact_bed() {
    let Some(lmp) = lammps() else { return };
    let mut s = GenerateSettings {
        seed: 11,
        ..Default::default()
    };
    s.packing.n = Some(60);
    s.sizes.dist = DistKind::Uniform;
    s.sizes.rmin = Some(0.5e-3);
    s.sizes.rmax = Some(1.0e-3);
    s.material.mu = Some(0.0);
    s.equilibrium.model = Model::Contact;
    let (bed, status) = granpack::pipeline::generate(&s, false).unwrap();
    assert_eq!(
        status.map(|s| s.name()),
        Some("converged"),
        "{:?}",
        bed.metrics
    );
    assert_eq!(bed.model, Model::Contact);
    assert!(bed.contacts.iter().any(|c| c.overlap > 0.0));
    assert_stays_put(&lmp, &bed, "contact-bed");
}

/// A polydisperse bed pushed out of equilibrium: every disk moved by up to
/// 1e-3 of its radius, contacts and wall contacts listed with `k_n overlap`
/// from the new positions. LAMMPS's force on every atom at the start must be
/// granpack's net load (contacts, walls, gravity) and its mass the bed's:
/// the mapping checked atom by atom where the forces are of order m g.
#[test]
fn lammps_forces_match_granpack_atom_by_atom() {
    let Some(lmp) = lammps() else { return };
    for mass in [MassModel::Sphere, MassModel::Disk] {
        let mut bed = small_bed(mass);
        bed.model = Model::Contact;
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut rand = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for d in &mut bed.disks {
            d.x += 2e-3 * d.r * rand();
            d.y += 2e-3 * d.r * rand() - 1e-3 * d.r;
        }
        let k = bed.material.k_n;
        bed.contacts.clear();
        bed.wall_contacts.clear();
        let n = bed.disks.len();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&bed.disks[i], &bed.disks[j]);
                let overlap = a.r + b.r - (a.x - b.x).hypot(a.y - b.y);
                if overlap > 0.0 {
                    bed.contacts.push(Contact {
                        i,
                        j,
                        overlap,
                        force: k * overlap,
                        tangential: 0.0,
                    });
                }
            }
            let d = &bed.disks[i];
            for wall in Wall::ALL {
                let overlap = bed.container.wall_overlap(wall, d.x, d.y, d.r);
                if overlap > 0.0 {
                    bed.wall_contacts.push(WallContact {
                        i,
                        wall,
                        overlap,
                        force: k * overlap,
                        tangential: 0.0,
                    });
                }
            }
        }
        assert!(bed.contacts.len() > n / 2 && bed.wall_contacts.len() > 2);
        let loads = granpack::balance::net_loads(&bed);
        let dir = tempdir(&format!("per-atom-{mass:?}"));
        io::write_bed(&bed, &dir.join("bed.data")).unwrap();
        // After `run 0` the forces are those of the starting configuration.
        let mut deck = std::fs::read_to_string(dir.join("bed.in")).unwrap();
        deck.push_str(
            "write_dump all custom forces.dump id mass fx fy modify sort id format float %.17g\n",
        );
        std::fs::write(dir.join("bed.in"), deck).unwrap();
        let out = Command::new(&lmp)
            .current_dir(&dir)
            .args([
                "-in", "bed.in", "-var", "nsteps", "0", "-log", "none", "-nocite",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        let dump = std::fs::read_to_string(dir.join("forces.dump")).unwrap();
        let rows: Vec<Vec<f64>> = dump
            .lines()
            .skip_while(|l| !l.starts_with("ITEM: ATOMS"))
            .skip(1)
            .map(|l| l.split_whitespace().map(num).collect())
            .collect();
        assert_eq!(rows.len(), n);
        let mut worst: f64 = 0.0;
        let mut largest: f64 = 0.0;
        for (k, row) in rows.iter().enumerate() {
            let d = &bed.disks[k];
            assert_eq!(row[0] as usize, k + 1);
            assert!(
                (row[1] / d.m - 1.0).abs() < 1e-13,
                "mass {} vs {}",
                row[1],
                d.m
            );
            let w = d.m * bed.material.g;
            let f = loads.force[k];
            let err = (row[2] - f[0]).hypot(row[3] - f[1]) / w;
            worst = worst.max(err);
            largest = largest.max(f[0].hypot(f[1]) / w);
        }
        eprintln!(
            "per-atom {mass:?}: max |F_lammps - F_granpack| / m g = {worst:.3e} (max |F| / m g = {largest:.3e})"
        );
        assert!(largest > 1.0, "the perturbation loads the bed");
        assert!(
            worst <= 1e-6,
            "max |F_lammps - F_granpack| / m g = {worst:e}"
        );
    }
}

/// End to end: `granpack generate --out bed.data` leaves a pair LAMMPS runs
/// as written, from the output directory; the other formats come along.
#[test]
fn cli_out_writes_files_lammps_runs_unedited() {
    let dir = tempdir("cli");
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_granpack"))
        .current_dir(&dir)
        .args([
            "generate", "--model", "none", "--n", "30", "--seed", "4", "-q",
        ])
        .args(["--rmin", "0.5mm", "--rmax", "1mm", "--no-timing"])
        .args([
            "--out",
            "sub/bed.data",
            "--out",
            "bed.vtk",
            "--out",
            "bed.vtu",
        ])
        .args(["--out", "bed.yade"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "sub/bed.data",
        "sub/bed.in",
        "bed.vtk",
        "bed.vtu",
        "bed.yade",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let Some(lmp) = lammps() else { return };
    let run = Command::new(&lmp)
        .current_dir(dir.join("sub"))
        .args([
            "-in", "bed.in", "-var", "nsteps", "100", "-log", "none", "-nocite",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success() && !stdout.contains("ERROR"),
        "{stdout}"
    );
    assert!(stdout.contains("  30 atoms\n"), "{stdout}");
}
