//! VTK for ParaView: disks as points, contacts as lines.
//!
//! Two files of the same content: legacy ASCII `POLYDATA` (`.vtk`) and XML
//! `UnstructuredGrid` (`.vtu`). Points are the disk centres (`z = 0`), in
//! placement order; cells are first one vertex per disk (so the points show
//! without a filter), then one line per listed disk-disk contact.
//!
//! Point data: `radius` (m), `mass` (kg), `overlap_sum` (sum of the
//! compressive overlaps `max(0, overlap)` of the disk's contacts, walls
//! included, m), `force_sum` (sum of `|normal force|` of its contacts, walls
//! included, N), `rotation` (`theta`, 0 when the bed has none, rad).
//! Cell data: `force` (normal force of the contact, N; 0 on the vertex
//! cells), `overlap` (m; 0 on the vertex cells). In ParaView, a `Glyph`
//! filter (sphere, scale by `radius`, factor 2) draws the disks, and the
//! lines coloured by `force` are the force chains.

use std::io::Write;

use crate::bed::Bed;

/// Per-disk sums over its contacts (walls included): compressive overlap and
/// `|normal force|`.
pub fn contact_sums(bed: &Bed) -> (Vec<f64>, Vec<f64>) {
    let n = bed.disks.len();
    let mut overlap = vec![0.0; n];
    let mut force = vec![0.0; n];
    for c in &bed.contacts {
        for k in [c.i, c.j] {
            overlap[k] += c.overlap.max(0.0);
            force[k] += c.force.abs();
        }
    }
    for c in &bed.wall_contacts {
        overlap[c.i] += c.overlap.max(0.0);
        force[c.i] += c.force.abs();
    }
    (overlap, force)
}

/// The point arrays in output order: name and values.
fn point_arrays(bed: &Bed) -> Vec<(&'static str, Vec<f64>)> {
    let (overlap, force) = contact_sums(bed);
    vec![
        ("radius", bed.disks.iter().map(|d| d.r).collect()),
        ("mass", bed.disks.iter().map(|d| d.m).collect()),
        ("overlap_sum", overlap),
        ("force_sum", force),
        (
            "rotation",
            bed.disks.iter().map(|d| d.theta.unwrap_or(0.0)).collect(),
        ),
    ]
}

/// The cell arrays: vertex cells (0) first, then the contacts.
fn cell_arrays(bed: &Bed) -> Vec<(&'static str, Vec<f64>)> {
    let n = bed.disks.len();
    let pad = |f: &dyn Fn(&crate::bed::Contact) -> f64| -> Vec<f64> {
        std::iter::repeat_n(0.0, n)
            .chain(bed.contacts.iter().map(f))
            .collect()
    };
    vec![
        ("force", pad(&|c| c.force)),
        ("overlap", pad(&|c| c.overlap)),
    ]
}

fn title(bed: &Bed) -> String {
    format!(
        "granpack {} bed, seed {}, model {}, {} disks, {} contacts (SI units)",
        bed.provenance.version,
        bed.provenance.seed,
        bed.model.name(),
        bed.disks.len(),
        bed.contacts.len()
    )
}

/// Writes legacy ASCII VTK (`# vtk DataFile Version 3.0`, `POLYDATA`).
pub fn write_legacy(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    let n = bed.disks.len();
    let m = bed.contacts.len();
    writeln!(w, "# vtk DataFile Version 3.0")?;
    // The title line is limited to 256 characters and must not be empty.
    let mut t = title(bed);
    t.truncate(255);
    writeln!(w, "{t}")?;
    writeln!(w, "ASCII")?;
    writeln!(w, "DATASET POLYDATA")?;
    writeln!(w, "POINTS {n} double")?;
    for d in &bed.disks {
        writeln!(w, "{:?} {:?} 0.0", d.x, d.y)?;
    }
    // Empty sections are left out (an empty bed is then a valid, empty dataset).
    if n > 0 {
        writeln!(w, "VERTICES {n} {}", 2 * n)?;
        for k in 0..n {
            writeln!(w, "1 {k}")?;
        }
    }
    if m > 0 {
        writeln!(w, "LINES {m} {}", 3 * m)?;
        for c in &bed.contacts {
            writeln!(w, "2 {} {}", c.i, c.j)?;
        }
    }
    if n == 0 {
        return Ok(());
    }
    writeln!(w, "POINT_DATA {n}")?;
    for (name, values) in point_arrays(bed) {
        writeln!(w, "SCALARS {name} double 1")?;
        writeln!(w, "LOOKUP_TABLE default")?;
        for v in values {
            writeln!(w, "{v:?}")?;
        }
    }
    writeln!(w, "CELL_DATA {}", n + m)?;
    for (name, values) in cell_arrays(bed) {
        writeln!(w, "SCALARS {name} double 1")?;
        writeln!(w, "LOOKUP_TABLE default")?;
        for v in values {
            writeln!(w, "{v:?}")?;
        }
    }
    Ok(())
}

fn data_array(
    w: &mut dyn Write,
    ty: &str,
    name: &str,
    components: usize,
    values: impl Iterator<Item = String>,
) -> std::io::Result<()> {
    write!(w, "        <DataArray type=\"{ty}\"")?;
    if !name.is_empty() {
        write!(w, " Name=\"{name}\"")?;
    }
    if components > 1 {
        write!(w, " NumberOfComponents=\"{components}\"")?;
    }
    writeln!(w, " format=\"ascii\">")?;
    for v in values {
        writeln!(w, "          {v}")?;
    }
    writeln!(w, "        </DataArray>")
}

/// Writes XML VTK (`UnstructuredGrid`, ASCII data arrays).
pub fn write_xml(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    let n = bed.disks.len();
    let m = bed.contacts.len();
    writeln!(w, "<?xml version=\"1.0\"?>")?;
    writeln!(w, "<!-- {} -->", title(bed))?;
    writeln!(
        w,
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
    )?;
    writeln!(w, "  <UnstructuredGrid>")?;
    writeln!(
        w,
        "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{}\">",
        n + m
    )?;
    writeln!(w, "      <PointData Scalars=\"radius\">")?;
    for (name, values) in point_arrays(bed) {
        data_array(
            w,
            "Float64",
            name,
            1,
            values.iter().map(|v| format!("{v:?}")),
        )?;
    }
    writeln!(w, "      </PointData>")?;
    writeln!(w, "      <CellData Scalars=\"force\">")?;
    for (name, values) in cell_arrays(bed) {
        data_array(
            w,
            "Float64",
            name,
            1,
            values.iter().map(|v| format!("{v:?}")),
        )?;
    }
    writeln!(w, "      </CellData>")?;
    writeln!(w, "      <Points>")?;
    data_array(
        w,
        "Float64",
        "",
        3,
        bed.disks.iter().map(|d| format!("{:?} {:?} 0.0", d.x, d.y)),
    )?;
    writeln!(w, "      </Points>")?;
    writeln!(w, "      <Cells>")?;
    let connectivity = (0..n)
        .map(|k| k.to_string())
        .chain(bed.contacts.iter().map(|c| format!("{} {}", c.i, c.j)));
    data_array(w, "Int64", "connectivity", 1, connectivity)?;
    let offsets = (1..=n).chain((1..=m).map(|c| n + 2 * c));
    data_array(w, "Int64", "offsets", 1, offsets.map(|o| o.to_string()))?;
    // VTK_VERTEX = 1, VTK_LINE = 3.
    let types = std::iter::repeat_n("1", n).chain(std::iter::repeat_n("3", m));
    data_array(w, "UInt8", "types", 1, types.map(str::to_string))?;
    writeln!(w, "      </Cells>")?;
    writeln!(w, "    </Piece>")?;
    writeln!(w, "  </UnstructuredGrid>")?;
    writeln!(w, "</VTKFile>")
}
